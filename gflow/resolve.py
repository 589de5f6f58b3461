"""A block's parameters resolved: convert (declared types and checks), validate (relations), prepare.

Every place that turns written parameter values into a ready block goes through
`resolve_block` (or `resolve_spec`, its front for a diagram's block entry): the checker,
which reports each Problem with its position and code; the target check, which needs a
hardware entry's ports; sweeps and tuning, which prepare a block again with new values.

    res = resolve_spec(spec, REGISTRY[spec.type], name="ctrl", overrides={"kp": 8.0})
    if res.ok:
        res.info.params      # prepared; res.info is the BlockInfo the plan takes
    else:
        res.text()           # every problem, one line

The stages run in order, and a stage runs only when the ones before it found nothing:
1. convert: each declared parameter from its written value (`Param.convert`: type, then the
   declarative checks), its default, or a problem 'required'; values given as `checked` are
   already converted and only checked again. A relative path is made relative to the file that
   writes it (as a subsystem's `diagram:` is).
2. validate: `Block.validate(p)`, the checks that relate parameters.
3. prepare: `instantiate` (the block's `prepare`, state size, initial state, timing); an
   exception here is a problem of the parameters, never a traceback.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Mapping

from .block import Block, BlockInfo, Params, convert_params, instantiate
from .loader import INVALID
from .params import ParamTypeError, PathType

STAGES = ("convert", "validate", "prepare")


@dataclass(frozen=True)
class Problem:
    """One reason a block's parameters do not resolve.

    stage: 'convert', 'validate' or 'prepare'; param: the parameter ('' for the block as a
    whole); what: 'required' for a missing parameter, else what is wrong; fix: how to mend it
    (validate's own fix; empty for the other stages, whose callers know the declaration).
    """

    stage: str
    param: str
    what: str
    fix: str = ""

    def text(self) -> str:
        if self.stage == "convert":
            return f"{self.param}: " + ("missing (it has no default)" if self.what == "required" else self.what)
        if self.stage == "validate":
            return self.what + (f" (fix: {self.fix})" if self.fix else "")
        return f"cannot be prepared: {self.what}"


@dataclass
class Resolved:
    """The outcome: the parameters as far as they got, the BlockInfo when prepared, the problems."""

    params: Params | None
    info: BlockInfo | None = None
    problems: list[Problem] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def text(self) -> str:
        """Every problem on one line, '; ' between them."""
        return "; ".join(p.text() for p in self.problems)


def written_values(spec, cls: type[Block]) -> tuple[dict[str, Any], dict[str, str]]:
    """(raw values, file each is written in) of a block entry's declared, readable parameters.

    Unknown names and values the loader could not read (reported by the loader and the
    checker) are left out, so their declaration's default or 'required' applies.
    """
    raw, files = {}, {}
    for k, v in spec.params.items():
        if cls.param(k) is None or v.value is INVALID:
            continue
        raw[k] = v.value
        files[k] = getattr(getattr(v, "pos", None), "file", "") or ""
    return raw, files


def resolve_spec(spec, cls: type[Block], *, name: str = "", overrides: Mapping[str, Any] | None = None,
                 upto: str = "prepare") -> Resolved:
    """Resolve a diagram's block entry, with `overrides` (raw values) replacing written ones."""
    raw, files = written_values(spec, cls)
    for k, v in (overrides or {}).items():
        raw[k] = v
        files.pop(k, None)
    return resolve_block(cls, raw, name=name, files=files, upto=upto)


def resolve_block(cls: type[Block], raw: Mapping[str, Any], *, name: str = "",
                  checked: Mapping[str, Any] | None = None, files: Mapping[str, str] | None = None,
                  upto: str = "prepare", trusted: Mapping[str, Any] | None = None) -> Resolved:
    """Convert, validate and prepare the parameters of a block of type cls (see the module docstring).

    raw: values as written; checked: values already converted, to be checked (they win over
    raw); trusted: values converted and checked before, as a checked diagram holds them (taken
    as they are: a sweep's variant checks only what it changes); files: the file each raw value
    is written in (for relative paths); upto: the last stage to run ('convert', 'validate' or
    'prepare'); name: the instance's name in its BlockInfo.
    """
    if upto not in STAGES:
        raise ValueError(f"upto must be one of {STAGES}, not {upto!r}")
    checked = dict(checked or {})
    known = {k: v for k, v in (trusted or {}).items() if k not in checked and k not in raw}
    params, found = convert_params(cls, {k: v for k, v in raw.items() if k not in checked}, known)
    problems = [Problem("convert", k, what) for k, what in found if k not in checked]
    for k, v in checked.items():
        decl = cls.param(k)
        if decl is None:
            problems.append(Problem("convert", k, f"{cls.type_name} has no parameter '{k}'"))
            continue
        try:
            decl.check(v)
        except ParamTypeError as e:
            problems.append(Problem("convert", k, str(e)))
        setattr(params, k, v)
    if problems:
        return Resolved(params, None, problems)
    _relative_paths(cls, params, files or {})
    if upto == "convert":
        return Resolved(params)
    block = cls()
    problems = [Problem("validate", pname, what, fix) for pname, what, fix in block.validate(params)]
    if problems or upto == "validate":
        return Resolved(params, None, problems)
    try:
        info = instantiate(name, cls, params)
    except Exception as e:  # noqa: BLE001 - values their checks let through: the user's to fix, not a traceback
        return Resolved(params, None, [Problem("prepare", "", f"{type(e).__name__}: {e}")])
    return Resolved(info.params, info)


def _relative_paths(cls: type[Block], params: Params, files: Mapping[str, str]) -> None:
    """A relative `path` parameter is relative to the file that writes it."""
    if not files:
        return
    for decl in cls.params:
        kind = getattr(decl.type, "inner", decl.type)
        value = getattr(params, decl.name, None)
        where = files.get(decl.name, "")
        if isinstance(kind, PathType) and isinstance(value, str) and not os.path.isabs(value) \
                and where and not where.startswith("<"):
            setattr(params, decl.name, os.path.join(os.path.dirname(where), value))
