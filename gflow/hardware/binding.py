"""Binding a compiled diagram's hardware blocks to its devices, by what each block declares (its IODecl)."""

from __future__ import annotations

from dataclasses import dataclass, field

from gflow.errors import HardwareError
from gflow.hardware.device_config import collect_entries, parse_device
from gflow.hardware.io import BoundIO, Device, LinxDevice
from gflow.hardware.serial_lines import SerialDevice
from gflow.samplegrid import SampleGrid

DEVICE_CLASSES = {"linx": LinxDevice, "serial": SerialDevice}


@dataclass
class Binding:
    """The devices of a run (not opened yet) and the hardware blocks bound to them."""

    devices: list[Device] = field(default_factory=list)
    blocks: list[BoundIO] = field(default_factory=list)


def hardware_blocks(checked, plan) -> list[BoundIO]:
    """Every hardware block of a checked diagram, with its declaration, sample grid and state slot."""
    found = []
    for i, atom in enumerate(checked.atoms):
        info = atom.info
        decl = info.block.hardware_io(info.params) if info.block.hardware else None
        if decl is None:
            continue
        if i not in plan.z_slices or not isinstance(info.timing, tuple):
            raise TypeError(f"{info.block.type_name}: a hardware block is sampled and keeps its reading or "
                            "command as its state (gflow/iodecl.py)")
        period, offset = info.timing
        found.append(BoundIO(info.name, info.block.type_name, decl, plan.z_slices[i], SampleGrid(period, offset)))
    return found


def bind(checked, plan, urls: dict[str, str] | None = None, baud: int | None = None) -> Binding:
    """Bind every hardware block of a checked (target hardware) diagram to its device.

    The diagram must have passed gflow.hardware_check.check_hardware: devices exist and
    their entries are valid. urls overrides devices' ports (--device), baud the LINX devices'
    baud (--baud, a rate the board takes: device_config.linx_baud_problem). The plan compiles as
    it stands (compile_plan(plan)): readings and commands pass through the blocks' states.
    """
    urls = urls or {}
    entries = collect_entries(checked.diagram, checked.target)
    by_device: dict[str, list[BoundIO]] = {}
    binding = Binding()
    for b in hardware_blocks(checked, plan):
        binding.blocks.append(b)
        by_device.setdefault(b.decl.device, []).append(b)
    for name, blocks in by_device.items():
        entry, pos = entries[name]
        cfg, problems = parse_device(name, entry, pos, urls.get(name), baud)
        if problems:
            raise HardwareError(f"device '{name}': {problems[0][1]}", device=name, code="E441")
        binding.devices.append(DEVICE_CLASSES[cfg.protocol](cfg, blocks))
    return binding
