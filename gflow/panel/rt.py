"""The real-time runner the panel paces its runs with: the one `gflow run --target hardware` uses, imported here only."""

from ..hardware.io import RunHook
from ..hardware.realtime import RealtimeRun, prepare_run, tick_period

__all__ = ["RealtimeRun", "RunHook", "prepare_run", "tick_period"]
