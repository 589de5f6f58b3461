"""python-control as gflow's companion: linear models out as control objects, control objects in as parameters.

Out: `Model.linearize` turns gflow's linearization (gflow.linearize, the one linearizer) into a
control.StateSpace or TransferFunction carrying the diagram's names. python-control keeps
'.' for 'system.signal' in its interconnect, so a gflow name 'beam.y' is 'beam_y' there
(`control_name`); a state is '<block>_x[k]' (the block's k-th state, in the order of A).

In: in the Python API's `set=`, a python-control TransferFunction or StateSpace given for a
whole block (`set={"beam": control.tf([337.5], [1, 8.1, 5994])}`) becomes the parameters of a
block that declares them: `num`/`den` (a transfer function in s or z) or `a`/`b`/`c`/`d` (a
state-space system). A block that declares a `sample_time` is sampled: it takes a discrete
system (its dt becomes the sample time), the others a continuous one. Which block types those
are comes from their declarations (`lti_types`), never from a list here.
"""

from __future__ import annotations

import numpy as np

FORMS = ("ss", "tf")
TF_PARAMS = ("num", "den")
SS_PARAMS = ("a", "b", "c", "d")


def control_name(name: str) -> str:
    """A gflow signal or state name as python-control accepts it: 'beam.y' -> 'beam_y'."""
    return name.replace(".", "_")


def is_lti(value) -> bool:
    """A python-control TransferFunction or StateSpace (control is imported only if the caller has it)."""
    import sys
    control = sys.modules.get("control")
    return control is not None and isinstance(value, (control.TransferFunction, control.StateSpace))


# --- out: a Linearization as control objects ----------------------------------------------------

def to_control(lin, *, loop: bool = False, form: str = "ss", name: str = ""):
    """The closed loop (input -> output) of a gflow Linearization, or with loop=True its loop
    transfer L = -(b / v) (docs/linear.md), named L_<b>, as a python-control object with gflow's names.

    form 'ss': the whole model (every state of the diagram, hidden modes too); 'tf': the
    minimal transfer function `gflow analyze` prints (built from its poles, zeros and gain)."""
    import control
    from .analysis import minimal_tf
    if form not in FORMS:
        raise ValueError(f"form must be 'ss' or 'tf', not {form!r}")
    m = lin.loop if loop else lin.closed
    if m is None:
        raise ValueError("this linearization has no loop: linearize with loop_at=SIGNAL")
    if loop:
        b = control_name(lin.loop_at)
        inputs, outputs, name = [f"{b}_in"], [f"{b}_out"], f"L_{b}"
    else:
        inputs, outputs = [control_name(s) for s in m.inputs], [control_name(s) for s in m.outputs]
    dt = 0 if m.dt is None else m.dt
    if form == "tf":
        tf, _, _ = minimal_tf(m)
        return control.tf(tf.num, tf.den, dt, inputs=inputs, outputs=outputs, name=control_name(name) or None)
    states = [control_name(s) for s in m.states] if len(m.states) == m.A.shape[0] else None
    return control.ss(m.A, m.B, m.C, m.D, dt, inputs=inputs, outputs=outputs, states=states,
                      name=control_name(name) or None)


# --- in: a control object as a block's parameters -----------------------------------------------

def lti_form(cls) -> str:
    """'tf' for a block type that declares num and den, 'ss' for a, b, c and d; '' otherwise."""
    names = {p.name for p in cls.params}
    return "tf" if set(TF_PARAMS) <= names else "ss" if set(SS_PARAMS) <= names else ""


def sampled(cls) -> bool:
    return cls.param("sample_time") is not None


def lti_types(registry) -> list[str]:
    """The block types that take a python-control object, by their declarations."""
    return sorted(t for t, cls in registry.items() if lti_form(cls))


def _timebase(sys) -> float | None:
    """0 continuous, a positive sample time, or None for a discrete system without one (dt=True)."""
    dt = sys.dt
    if dt is None or dt is False or dt == 0:
        return 0.0
    return None if dt is True else float(dt)


def lti_params(sys, cls, block: str, registry) -> tuple[dict, str, str]:
    """The parameters sys gives block (of type cls): (params, '', '') or ({}, what is wrong, fix)."""
    import control
    kind = "TransferFunction" if isinstance(sys, control.TransferFunction) else "StateSpace"
    form = lti_form(cls)
    if not form:
        return {}, (f"block '{block}' ({cls.type_name}) takes no python-control {kind}: only blocks with "
                    "num/den or a/b/c/d parameters do"), "use one of: " + ", ".join(lti_types(registry))
    dt, want_sampled = _timebase(sys), sampled(cls)
    if want_sampled and dt == 0:
        return {}, f"block '{block}' ({cls.type_name}) is sampled but the {kind} is continuous", \
            "discretise it first, e.g. control.c2d(sys, T), or use a continuous block type"
    if not want_sampled and dt != 0:
        return {}, f"block '{block}' ({cls.type_name}) is continuous but the {kind} is discrete (dt = {sys.dt})", \
            "give a continuous system (dt = 0), or use a sampled block type"
    if form == "tf":
        if sys.ninputs != 1 or sys.noutputs != 1:
            return {}, (f"block '{block}' ({cls.type_name}) is single-input single-output; the {kind} has "
                        f"{sys.ninputs} inputs and {sys.noutputs} outputs"), "give a SISO system, e.g. sys[0, 0]"
        tf = control.tf(sys) if kind == "StateSpace" else sys
        params = {"num": _floats(tf.num[0][0]), "den": _floats(tf.den[0][0])}
    else:
        ss = control.ss(sys)
        params = {k: np.atleast_2d(np.asarray(getattr(ss, k.upper()), dtype=float)).tolist() for k in SS_PARAMS}
    if want_sampled and dt:
        params["sample_time"] = dt
    return params, "", ""


def _floats(v) -> list[float]:
    return [float(c) for c in np.real_if_close(np.atleast_1d(v))]
