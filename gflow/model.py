"""Diagram, BlockSpec, Wire, PortRef: a diagram as written, with source positions; no numerics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .errors import NOWHERE, Pos


@dataclass
class Value:
    """A value from the file and where it was written."""

    value: Any
    pos: Pos = NOWHERE


@dataclass
class BlockSpec:
    name: str
    type: str
    params: dict[str, Value] = field(default_factory=dict)
    pos: Pos = NOWHERE            # where the block's name is written
    type_pos: Pos = NOWHERE       # where its type is written
    hardware: "BlockSpec | None" = None
    doc: str = ""
    subsystem: "Diagram | None" = None  # resolved by the loader for type: subsystem


@dataclass(frozen=True)
class PortRef:
    block: str
    port: str | None  # None: the shorthand for a block's only port on that side
    pos: Pos = NOWHERE

    def __str__(self) -> str:
        return self.block if self.port is None else f"{self.block}.{self.port}"


@dataclass
class Wire:
    src: PortRef
    dst: PortRef
    pos: Pos = NOWHERE
    text: str = ""


@dataclass
class Diagram:
    path: str
    name: str = ""
    description: str = ""
    version: int = 1
    simulation: dict[str, Value] = field(default_factory=dict)
    blocks: dict[str, BlockSpec] = field(default_factory=dict)
    wires: list[Wire] = field(default_factory=list)
    log: list[PortRef] | None = None
    units: dict[str, Value] = field(default_factory=dict)  # signal -> unit label
    devices: dict[str, dict[str, Value]] = field(default_factory=dict)
    device_pos: dict[str, Pos] = field(default_factory=dict)
    pos: Pos = NOWHERE
    section_pos: dict[str, Pos] = field(default_factory=dict)
    panel: object = None  # the 'panel:' section's YAML node (gflow.panel.spec reads it)
