"""Real-time loop bookkeeping: tick lateness statistics and a token-bucket rate limiter.

Times are wall-clock seconds from the event loop's monotonic clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np


class RingStats:
    """The last ``capacity`` samples of a quantity (s) with percentiles on demand."""

    def __init__(self, capacity: int = 8192) -> None:
        self._buf = np.zeros(capacity, dtype=np.float64)
        self._n = 0
        self.count = 0
        self.max = 0.0

    def add(self, x: float) -> None:
        self._buf[self.count % self._buf.size] = x
        self.count += 1
        self._n = min(self._n + 1, self._buf.size)
        if x > self.max:
            self.max = x

    def values(self) -> np.ndarray[Any, np.dtype[np.float64]]:
        """The retained samples, oldest first."""
        if self._n < self._buf.size:
            return self._buf[: self._n].copy()
        i = self.count % self._buf.size
        return np.concatenate([self._buf[i:], self._buf[:i]])

    def percentile(self, q: float) -> float:
        """``q``-th percentile (0..100) of the retained samples, 0 when empty."""
        if self._n == 0:
            return 0.0
        return float(np.percentile(self._buf[: self._n], q))


class TickStats:
    """How late each tick started against its absolute deadline, and what a tick cost."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.lateness = RingStats()
        self.work = RingStats()  # step + publish time per tick (s)
        self.late_ticks = 0  # ticks that started more than one period late
        self.reanchors = 0  # times the schedule was moved because it fell too far behind
        self.skipped_ticks = 0  # ticks given up by re-anchoring
        self.watchdog_holds = 0  # times the loop watchdog held the robot (ticks too late)

    def record(self, lateness_s: float, work_s: float) -> None:
        self.lateness.add(lateness_s)
        self.work.add(work_s)
        if lateness_s > self.period_s:
            self.late_ticks += 1

    def summary(self) -> dict[str, float | int]:
        """Milliseconds, over the last samples (the ring), plus lifetime counters."""
        return {
            "ticks": self.lateness.count,
            "lateness_p50_ms": round(self.lateness.percentile(50) * 1e3, 3),
            "lateness_p99_ms": round(self.lateness.percentile(99) * 1e3, 3),
            "lateness_max_ms": round(self.lateness.max * 1e3, 3),
            "work_p50_ms": round(self.work.percentile(50) * 1e3, 3),
            "work_p99_ms": round(self.work.percentile(99) * 1e3, 3),
            "late_ticks": self.late_ticks,
            "reanchors": self.reanchors,
            "skipped_ticks": self.skipped_ticks,
            "watchdog_holds": self.watchdog_holds,
        }


class TokenBucket:
    """``rate`` tokens/s up to ``burst``; each message takes one token."""

    def __init__(self, rate: float, burst: float, now: float) -> None:
        self.rate = rate
        self.burst = burst
        self._tokens = burst
        self._t = now

    def take(self, now: float) -> bool:
        """Take a token at time ``now`` (s); False when the bucket is empty."""
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate)
        self._t = now
        if self._tokens >= 1.0:
            self._tokens -= 1.0
            return True
        return False
