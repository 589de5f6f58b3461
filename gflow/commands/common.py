"""Options and helpers shared by the sub-commands (diagram settings, --set, --device)."""

from __future__ import annotations

import argparse

import yaml

from ..errors import Diagnostic, DiagramError, Pos
from ..loader import DiagramLoader
from ..solvers import SOLVERS

SETTING_OPTIONS = (
    ("--solver", "solver", str, "ODE solver: " + ", ".join(SOLVERS)),
    ("--stop", "stop", float, "stop time, s"),
    ("--step", "step", float, "fixed step (adaptive: first step), s"),
    ("--rtol", "rtol", float, "relative tolerance (adaptive solvers)"),
    ("--atol", "atol", float, "absolute tolerance (adaptive solvers)"),
    ("--min-step", "min_step", float, "smallest step (adaptive solvers), s"),
    ("--max-step", "max_step", float, "largest step (adaptive solvers), s"),
    ("--output-step", "output_step", float, "logging grid, s"),
)


def add_setting_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("simulation settings (override the diagram's 'simulation:')")
    for flag, dest, typ, help_ in SETTING_OPTIONS:
        g.add_argument(flag, dest=dest, type=typ, default=None, help=help_)


def add_force_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--force", action="store_true",
                   help="run even past the limits on steps, logged values and states (docs/format.md, Limits)")


def add_set_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="BLOCK.PARAM=VALUE",
                   help="change a block parameter, e.g. --set pid.kp=8 --set beam.den=[1,8.1,5994]")


def add_target_options(p: argparse.ArgumentParser, targets: tuple[str, ...] = ("simulation", "hardware"),
                       help_: str = "simulation (default) or hardware: blocks with a 'hardware:' entry use it") -> None:
    p.add_argument("--target", choices=targets, default="simulation", help=help_)
    p.add_argument("--device", dest="devices", action="append", default=[], metavar="NAME=URL",
                   help="override a device's port: a path or a pyserial URL such as socket://127.0.0.1:5555")


def add_discretize_option(p: argparse.ArgumentParser) -> None:
    from ..settings import DISCRETIZE
    p.add_argument("--discretize", choices=DISCRETIZE, default=None,
                   help="--target deployed: how continuous blocks on the chip are made discrete (default: the "
                        "diagram's simulation: discretize:, tustin when it has none)")


def settings_from(args) -> dict:
    return {dest: getattr(args, dest, None) for _, dest, _, _ in SETTING_OPTIONS}


def _cli_error(what: str, fix: str) -> DiagramError:
    return DiagramError([Diagnostic(Pos("<command line>"), "E115", what, fix=fix)])


def _key_value(item: str, option: str, example: str) -> tuple[str, str]:
    """(key, value) of one KEY=VALUE given to option, split at the first '='."""
    if "=" not in item:
        raise _cli_error(f"{option} '{item}' needs '='", f"write {option} {example}")
    key, value = item.split("=", 1)
    return key, value


def parse_sets(items: list[str]) -> dict:
    """--set block.param=value: the value read as a YAML scalar or list (safe loading)."""
    out = {}
    for item in items:
        key, text = _key_value(item, "--set", "block.param=value")
        try:
            out[key.strip()] = yaml.load(text, Loader=DiagramLoader)  # as a diagram reads it: 'on' is text
        except yaml.YAMLError:
            raise _cli_error(f"--set {key}: cannot read the value '{text}'",
                             "write a number, a list such as [1, 8.1, 5994], or text") from None
    return out


def parse_devices(items: list[str]) -> dict:
    """--device name=url: the port to use for a device."""
    out = {}
    for item in items:
        name, url = _key_value(item, "--device", "nano=/dev/ttyUSB0")
        out[name.strip()] = url.strip()
    return out
