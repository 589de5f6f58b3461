"""The Python API: load a diagram, check it, build and compile its plan, run it.

    import gflow
    model = gflow.load("diagrams/maglev_pid.yaml", set={"pid.kp": 8})
    result = model.run(stop=1.0)
    result["beam.y"]
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .budget import StepGuard, refuse_work
from .check import CheckedDiagram, check_diagram
from .compile import CompiledSystem, compile_plan
from .errors import DiagnosticSink, Pos
from .library import load_library
from .loader import load_diagram
from .model import Diagram, Value
from .plan import ExecutionPlan, build_plan
from .results import Result
from .settings import SimSettings, replace_settings
from .simulate import simulate


def apply_sets(diagram: Diagram, sets: dict[str, Any], sink: DiagnosticSink, target: str = "simulation") -> None:
    """Apply `block.param=value` edits (from --set or the API) to the loaded diagram; under
    target hardware a block's `hardware:` entry is the one edited (and walked into)."""
    cli = Pos("<command line>")
    for key, value in sets.items():
        if "." not in key:
            sink.error(cli, "E115", f"--set '{key}' must be 'block.param=value'",
                       fix="name the block and the parameter, e.g. --set pid.kp=8")
            continue
        path, param = key.rsplit(".", 1)
        d = diagram
        parts = path.split("/")
        spec = None
        for n, part in enumerate(parts):
            spec = d.blocks.get(part)
            if spec is not None and target == "hardware" and spec.hardware is not None:
                spec = spec.hardware
            if spec is None:
                from .errors import did_you_mean
                sink.error(cli, "E115", f"--set {key}: no block '{'/'.join(parts[:n + 1])}'",
                           fix=did_you_mean(part, d.blocks) or "blocks: " + ", ".join(d.blocks))
                break
            if n < len(parts) - 1:
                if spec.subsystem is None:
                    sink.error(cli, "E115", f"--set {key}: '{part}' is not a subsystem",
                               fix="'a/b.param' sets parameter param of block b inside subsystem a")
                    spec = None
                    break
                d = spec.subsystem
        if spec is not None:
            spec.params[param] = Value(value, cli)


@dataclass
class Model:
    """A checked, planned and compiled diagram, ready to run."""

    diagram: Diagram
    checked: CheckedDiagram
    plan: ExecutionPlan
    system: CompiledSystem

    @property
    def settings(self) -> SimSettings:
        return self.checked.settings

    def run(self, progress=None, *, force: bool = False, **overrides) -> Result:
        """Simulate; overrides as in the diagram's `simulation:` section; progress(t, stats) hears
        where a long run is (every 2,048 accepted steps). A run past the limits of gflow.budget
        (steps, logged values, states) raises DiagramError before it starts, unless force."""
        s = self.settings
        if overrides:
            s = replace_settings(s, **overrides)  # checked as the file's settings are: DiagramError
        refuse_work(self.plan, s, force=force)
        result = simulate(self.system, s, progress=StepGuard(progress, force=force))
        result.units = {k: u for k, u in self.checked.units.items() if k in result.data}
        return result


def check(path: str, *, target: str = "simulation", settings: dict | None = None,
          set: dict | None = None, sink: DiagnosticSink | None = None):
    """Load and check a diagram, plan included; returns (diagram, checked, plan) or raises."""
    load_library()
    own = sink is None
    sink = sink or DiagnosticSink()
    diagram = load_diagram(path, sink)
    if set:
        apply_sets(diagram, set, sink, target)
    checked = check_diagram(diagram, sink, target=target, overrides=settings or {})
    plan = build_plan(checked, sink) if checked is not None else None
    if own:
        sink.raise_if_errors()
    return diagram, checked, plan


def load(path: str, *, target: str = "simulation", settings: dict | None = None,
         set: dict | None = None) -> Model:
    """Load, check, plan and compile; a DiagramError lists every mistake."""
    diagram, checked, plan = check(path, target=target, settings=settings, set=set)
    return Model(diagram, checked, plan, compile_plan(plan))


def run(path: str, *, set: dict | None = None, **settings) -> Result:
    """Load and simulate in one call; settings as in the diagram's `simulation:` section."""
    return load(path, settings=settings, set=set).run()
