"""The Python API: load a diagram, check it, build and compile its plan, run it.

    import gflow
    model = gflow.load("diagrams/maglev_pid.yaml", set={"pid.kp": 8})
    result = model.run(stop=1.0)
    result["beam.y"]
"""

from __future__ import annotations

from dataclasses import dataclass, field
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
    target hardware a block's `hardware:` entry is the one edited (and walked into). In the
    API a python-control object may be given for a whole block (`{"beam": control.tf(...)}`):
    it sets the parameters it stands for (gflow.lti)."""
    from .lti import is_lti
    cli = Pos("<command line>")
    for key, value in sets.items():
        whole = is_lti(value)
        if "." not in key and not whole:
            sink.error(cli, "E115", f"--set '{key}' must be 'block.param=value'",
                       fix="name the block and the parameter, e.g. --set pid.kp=8")
            continue
        if whole and "." in key:
            sink.error(cli, "E115", f"set '{key}': a python-control {type(value).__name__} sets a whole block",
                       fix=f"name the block alone: set={{'{key.rsplit('.', 1)[0]}': sys}}")
            continue
        path, param = (key, None) if whole else key.rsplit(".", 1)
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
        if spec is not None and whole:
            _set_lti(spec, key, value, sink, cli)
        elif spec is not None:
            spec.params[param] = Value(value, cli)


def _set_lti(spec, key: str, sys, sink: DiagnosticSink, cli: Pos) -> None:
    """A python-control object's parameters on the block entry spec, or an E115 saying why it cannot take it."""
    from .block import REGISTRY
    from .lti import lti_params
    cls = REGISTRY.get(spec.type)
    if cls is None:
        sink.error(cli, "E115", f"set '{key}': block '{key}' has the unknown type '{spec.type}'")
        return
    params, what, fix = lti_params(sys, cls, key, REGISTRY)
    if what:
        sink.error(cli, "E115", f"set '{key}': {what}", fix=fix)
    for k, v in params.items():
        spec.params[k] = Value(v, cli)


@dataclass
class Model:
    """A checked, planned and compiled diagram, ready to run."""

    diagram: Diagram
    checked: CheckedDiagram
    plan: ExecutionPlan
    system: CompiledSystem
    sets: dict = field(default_factory=dict)  # the set= it was loaded with (its picture draws them)
    target: str = "simulation"

    @property
    def settings(self) -> SimSettings:
        return self.checked.settings

    def __repr__(self) -> str:
        from .notebook import model_text
        return model_text(self)

    def _repr_svg_(self) -> str:
        """A notebook shows the model as its diagram: `gflow draw`'s SVG."""
        from .notebook import model_svg
        return model_svg(self)

    def linearize(self, input: str, output: str, *, loop_at: str | None = None, form: str = "ss",
                  at: float | None = None, input_value: float | None = None):
        """The linearized diagram as a python-control object named with its signals ('beam.y' is
        'beam_y': control keeps '.' for 'system.signal'), by gflow's linearization (`gflow analyze`).

        Without loop_at: the closed loop from `input` to `output`. With loop_at=SIGNAL: the loop
        transfer L = -(SIGNAL / v) with v injected where SIGNAL is read (docs/linear.md), input
        SIGNAL_in, output SIGNAL_out; `input` still says where the operating point's input is.
        form 'ss' (a control.StateSpace, every state named '<block>_x[k]') or 'tf' (the minimal
        control.TransferFunction `gflow analyze` prints). at / input_value: the operating point,
        as `gflow analyze --at / --input-value`. Raises LinearizationError (E330) naming the blocks."""
        from .linearize import linearize
        from .lti import to_control
        lin = linearize(self, input, output, loop_at=loop_at, at=at, input_value=input_value)
        return to_control(lin, loop=loop_at is not None, form=form, name=self.diagram.name)

    def run(self, progress=None, *, force: bool = False, backend: str | None = None, **overrides) -> Result:
        """Simulate; overrides as in the diagram's `simulation:` section; progress(t, stats) hears
        where a long run is (every 2,048 accepted steps). A run past the limits of gflow.budget
        (steps, logged values, states) raises DiagramError before it starts, unless force.
        backend: "auto" (default: the loop in C where it can run there), "c" or "python" (gflow.simulate)."""
        s = self.settings
        if overrides:
            s = replace_settings(s, **overrides)  # checked as the file's settings are: DiagramError
        refuse_work(self.plan, s, force=force)
        result = simulate(self.system, s, progress=StepGuard(progress, force=force), backend=backend)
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
    return Model(diagram, checked, plan, compile_plan(plan), sets=dict(set or {}), target=target)


def run(path: str, *, set: dict | None = None, backend: str | None = None, **settings) -> Result:
    """Load and simulate in one call; settings as in the diagram's `simulation:` section; backend as Model.run's."""
    return load(path, settings=settings, set=set).run(backend=backend)
