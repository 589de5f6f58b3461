"""Kernels: a block's arithmetic written once, as statements, fused into runs and rendered as its methods.

A block gives its arithmetic in one of two ways (gflow.block's contract, item 9):

- `KernelMethods`: the block writes `arithmetic(p, w)`, a Kernel of statements in the
  expression form (gflow.codegen.form), its parameter values written by the literal writer w.
  A single run pastes them, on floats, into its generated functions (compile.py); a batch
  pastes their numpy rendering; and the block's `output`, `derivative` and `modes` methods are
  that numpy rendering too (gflow.codegen.derive), so all three run the same arithmetic. A
  block with discrete state (sampled) writes `update` statements (the next state zn<k>): its
  `update` method is their numpy rendering, which the runs call at the sample hits (its state
  lives in Z), and the deployed model renders the same statements in C at the tick.
- `LinearKernel`: a linear block's kernel is generated from its (A, B, C, D) (`linearize`);
  its methods are the matrix products of the same form.

Blocks with neither (cubic table lookups, MAJOR-state blocks, hardware twins) are called
through their hand-written methods. The contract test checks every kernel against the methods.
"""

from __future__ import annotations

import weakref

from .codegen import derive, linear
from .codegen.form import Kernel, NotScalar, rename
from .codegen.literals import FLOATS, FloatLiterals, TableLiterals
from .codegen.python_floats import NAMESPACE as HELPERS

__all__ = ["FLOATS", "HELPERS", "FloatLiterals", "Kernel", "KernelMethods", "LinearKernel", "NotScalar",
           "TableLiterals", "derived", "rename"]

KERNEL_ORDER = 12  # up to this many states a linear block's kernel is written out, entry by entry

_DERIVED: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def derived(block, p) -> derive.Methods:
    """The methods made from block.arithmetic(p, ...), compiled at the first call for these parameters
    (a Params object is read once: new values come in a new Params, as prepare and batches make them)."""

    made = _DERIVED.get(p)
    if made is None:
        table: list = []
        k = block.arithmetic(p, TableLiterals(table))
        if k is None:
            raise NotImplementedError(f"{block.type_name} has no arithmetic for these parameters")
        made = derive.methods(k, block.type_name, len(block.input_ports(p)), block.state_size(p),
                              len(block.output_ports(p)), block.mode_count(p), table)
        _DERIVED[p] = made
    return made


class KernelMethods:
    """A block whose arithmetic is its `arithmetic(p, w)` statements; put it before Block in the bases.

    The kernel a run fuses is those statements written with the run's writer, and output,
    derivative, modes and update are their numpy rendering. A block whose arithmetic depends on the
    parameters may return None from `arithmetic` for some of them and handle those in its own
    method, calling this one (super()) otherwise.
    """

    def arithmetic(self, p, w) -> Kernel | None:
        raise NotImplementedError(f"{type(self).__name__} declares KernelMethods but no arithmetic()")

    def kernel(self, p, w=FLOATS):
        return self.arithmetic(p, FLOATS if w is None else w)

    def output(self, t, x, u, p):
        return derived(self, p).output(t, x, u)

    def derivative(self, t, x, u, p, m=None):
        d = derived(self, p).derivative
        if d is None:
            raise NotImplementedError(f"{self.type_name} has continuous states but no derivative statements")
        return d(t, x, u, m)

    def modes(self, t, x, u, p):
        fn = derived(self, p).modes
        if fn is None:
            raise NotImplementedError(f"{self.type_name} declares modes but no modes statements")
        return fn(t, x, u)

    def update(self, t, x, u, p):
        fn = derived(self, p).update
        if fn is None:
            raise NotImplementedError(f"{self.type_name} has discrete state but no update statements")
        return fn(t, x, u)


class LinearKernel:
    """A linear block whose kernel is generated from its (A, B, C, D); put it before Block in the bases.

    `fusable(p)` says when the kernel applies (by default: continuous or sampled, at most
    KERNEL_ORDER states); a linearize that cannot take parameters stacked per variant (a
    ValueError or TypeError) leaves the block to its methods. A continuous block's kernel is
    y = C x + D u and dx = A x + B u; a sampled one's (its linearize gives the discrete matrices)
    y = C x + D u and the update zn = A x + B u.
    """

    def fusable(self, p) -> bool:
        timing = self.timing(p)
        return (timing is None or isinstance(timing, tuple)) and self.state_size(p) <= KERNEL_ORDER

    def kernel(self, p, w=FLOATS):
        if not self.fusable(p):
            return None
        try:
            A, B, C, D = self.linearize(p)[:4]
            k = linear.statements(A, B, C, D, FLOATS if w is None else w)
        except (ValueError, TypeError):
            return None
        if self.timing(p) is None:
            return k
        return Kernel(output=k.output, update=tuple("zn" + s[2:] for s in k.derivative))  # dx<i> = ...
