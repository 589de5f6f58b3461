"""The real-time runner the panel paces its runs with: the one `gflow run --target hardware` uses, imported here only."""

from ..hardware.realtime import RealtimeRun, prepare_run, tick_period

__all__ = ["RealtimeRun", "prepare_run", "tick_period"]
