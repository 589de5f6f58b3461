"""Fixtures shared by the test modules below tests/."""

from __future__ import annotations

import pytest

import gflow.blocks.math


@pytest.fixture
def ctrl_c_after_half_a_second(monkeypatch):
    """Every gain block raises KeyboardInterrupt, as Ctrl-C does, once t is past 0.5 s."""
    real = gflow.blocks.math.Gain.output

    def interrupting(self, t, x, u, p):
        if t > 0.5:
            raise KeyboardInterrupt
        return real(self, t, x, u, p)
    monkeypatch.setattr(gflow.blocks.math.Gain, "output", interrupting)
    monkeypatch.setattr(gflow.blocks.math.Gain, "kernel", lambda self, p, w=None: None)  # so that the method runs
