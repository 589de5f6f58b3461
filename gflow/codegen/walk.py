"""The walk of an execution plan: what each generated function computes, block by block, in order.

Every rendering of a plan's functions reads the same Steps (the Python of gflow.compile's
Generator, the C of gflow.native.emit), so both compute the same blocks, held or fresh, by
kernel or by method call, in the plan's order. `PlanWalk` is the Generator's base: it reads
the generator's plan, atoms (the plan's checked atoms), kernels (block -> Kernel) and
log_atoms (the blocks of the logged signals).
"""

from __future__ import annotations

from typing import NamedTuple


class Step(NamedTuple):
    """One thing a generated function does for one block: `how` is 'held' (its outputs read from H),
    'kernel' (its statements for role), 'call' (its method for role) or 'store' (its outputs, just
    computed, written to H); role is 'output', 'derivative' or 'modes'. An algebraic loop solved
    (gflow.algebraic) is a Step('solve', its first block, the AlgebraicLoop) before its blocks' steps."""

    how: str
    block: int
    role: str


class PlanWalk:
    """Which blocks each function needs and how each is computed."""

    def held(self, i: int) -> bool:
        """Whether block i's outputs are held between samples (in H): sampled, or inheriting a rate."""
        return self.plan.kind(i) == "discrete" or i in self.plan.inherited

    def deps(self, i: int, fresh: set[int]) -> list[int]:
        if (self.held(i) and i not in fresh) or not self.atoms[i].info.feedthrough:
            return []
        return [d[0] for d in self.atoms[i].drivers]

    def closure(self, targets, fresh: set[int]) -> set[int]:
        need: set[int] = set()
        stack = list(targets)
        while stack:
            i = stack.pop()
            if i not in need:
                need.add(i)
                stack.extend(self.deps(i, fresh))
        return need

    def driver_atoms(self, blocks) -> list[int]:
        return [d[0] for i in blocks for d in self.atoms[i].drivers if d is not None]

    def output_steps(self, need: set[int], fresh: set[int]) -> list[Step]:
        """The outputs of the blocks in need, in the plan's order; held ones read from H unless fresh."""
        steps: list[Step] = []
        for i in self.plan.order:
            if i in self.plan.loop_of:  # an algebraic loop, where its first block stands (gflow.algebraic)
                if i == self.plan.loop_of[i].blocks[0]:
                    from ..algebraic import loop_steps
                    steps += loop_steps(self, self.plan.loop_of[i], need, fresh)
                continue
            if i in need and self.atoms[i].info.outputs:
                steps += self.block_steps(i, fresh)
        return steps

    def block_steps(self, i: int, fresh: set[int]) -> list[Step]:
        """Block i's outputs: read from H when held and not fresh; else computed (and stored when held)."""
        if self.held(i) and i not in fresh:
            return [Step("held", i, "output")]
        how = Step("kernel" if i in self.kernels else "call", i, "output")
        return [how, Step("store", i, "output")] if self.held(i) else [how]

    def derivative_steps(self) -> list[Step]:
        return [Step("kernel" if i in self.kernels else "call", i, "derivative") for i in sorted(self.plan.x_slices)]

    def modes_steps(self) -> list[Step]:
        return [Step("kernel" if i in self.kernels and self.kernels[i].modes else "call", i, "modes")
                for i in sorted(self.plan.m_slices)]

    def steps(self, function: str) -> list[Step]:
        """The walk of 'rhs' (the outputs the derivatives read, then the derivatives), 'signals' (the
        outputs the log reads) or 'modes' (the outputs the modes read, then the modes)."""
        if function == "rhs":
            need = self.closure(self.driver_atoms(sorted(self.plan.x_slices)), set())
            return self.output_steps(need, set()) + self.derivative_steps()
        if function == "signals":
            return self.output_steps(self.closure(self.log_atoms, set()), set())
        if function == "modes":
            need = self.closure(self.driver_atoms(sorted(self.plan.m_slices)), set())
            return self.output_steps(need, set()) + self.modes_steps()
        raise ValueError(f"no walk named {function!r}")
