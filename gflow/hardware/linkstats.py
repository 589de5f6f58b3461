"""What a LINX session reports: the link's counters and round trips, and what the board said about itself."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

RTT_HISTORY = 4096


@dataclass
class LinkStats:
    """What the link did: requests answered, retries, timeouts, resends, stale or mismatched
    answers, rejected frames, bytes, and round-trip times (running stats plus the recent ones).

    fast_resends counts the retries sent at once after a rejected answer (bad checksum, a
    frame cut short, a wrong packet number, status 2), without waiting for the timeout;
    early_resends the retries after a silence much longer than the recent round trips."""

    frames: int = 0
    retries: int = 0
    timeouts: int = 0
    resends: int = 0
    fast_resends: int = 0
    early_resends: int = 0
    stale: int = 0
    mismatches: int = 0
    rejected: int = 0
    truncated: int = 0
    bytes_out: int = 0
    bytes_in: int = 0
    rtt_s: deque = field(default_factory=lambda: deque(maxlen=RTT_HISTORY))
    rtt_count: int = 0
    rtt_mean_s: float = 0.0
    rtt_min_s: float = math.inf
    rtt_max_s: float = 0.0
    _rtt_m2: float = 0.0

    def record_rtt(self, dt: float) -> None:
        self.rtt_s.append(dt)
        self.rtt_count += 1
        delta = dt - self.rtt_mean_s
        self.rtt_mean_s += delta / self.rtt_count
        self._rtt_m2 += delta * (dt - self.rtt_mean_s)
        self.rtt_min_s = min(self.rtt_min_s, dt)
        self.rtt_max_s = max(self.rtt_max_s, dt)

    @property
    def rtt_std_s(self) -> float:
        return math.sqrt(self._rtt_m2 / (self.rtt_count - 1)) if self.rtt_count > 1 else 0.0

    def summary(self) -> str:
        rtt = (f"round trip mean {self.rtt_mean_s * 1e3:.2f} ms (min {self.rtt_min_s * 1e3:.2f}, "
               f"max {self.rtt_max_s * 1e3:.2f}, std {self.rtt_std_s * 1e3:.2f})" if self.rtt_count else "no round trips")
        return (f"{self.frames} frames, {self.retries} retries ({self.fast_resends} at once, {self.early_resends} "
                f"early), {self.timeouts} timeouts, "
                f"{self.resends} resends, {self.stale} stale, {self.mismatches} mismatched, {self.rejected} rejected; "
                f"{rtt}")


@dataclass(frozen=True)
class DeviceInfo:
    """What the board said about itself when the session opened. firmware is 'gflow N' when
    the device name announces gflow's firmware, else 'stock LINX'."""

    url: str
    device_id: tuple[int, int]
    api_version: tuple[int, int, int]
    name: str
    max_baud: int
    baud: int
    ai_reference_uv: int
    channels: dict[str, tuple[int, ...]]
    exchange_supported: bool | None
    firmware: str = "stock LINX"
