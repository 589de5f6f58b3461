"""Kernels: a block's arithmetic written once, as statements, fused into runs and rendered as its methods.

A block gives its arithmetic in one of two ways (gflow.block's contract, item 9):

- `KernelMethods`: the block writes `arithmetic(p, w)`, a Kernel of statements in the
  expression form (gflow.codegen.form), its parameter values written by the literal writer w.
  A single run pastes them, on floats, into its generated functions (compile.py); a batch
  pastes their numpy rendering; and the block's `output`, `derivative` and `modes` methods are
  that numpy rendering too (gflow.codegen.derive), so all three run the same arithmetic.
- `LinearKernel`: a linear block's kernel is generated from its (A, B, C, D) (`linearize`);
  its methods are the matrix products of the same form.

Blocks with neither (cubic table lookups, sampled and MAJOR-state blocks, hardware twins) are called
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
    derivative and modes are their numpy rendering. A block whose arithmetic depends on the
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


class LinearKernel:
    """A linear block whose kernel is generated from its (A, B, C, D); put it before Block in the bases.

    `fusable(p)` says when the kernel applies (by default: continuous, at most KERNEL_ORDER
    states); a linearize that cannot take parameters stacked per variant (a ValueError or
    TypeError) leaves the block to its methods.
    """

    def fusable(self, p) -> bool:
        return self.timing(p) is None and self.state_size(p) <= KERNEL_ORDER

    def kernel(self, p, w=FLOATS):
        if not self.fusable(p):
            return None
        try:
            A, B, C, D = self.linearize(p)[:4]
            return linear.statements(A, B, C, D, FLOATS if w is None else w)
        except (ValueError, TypeError):
            return None
