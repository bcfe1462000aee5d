"""Simulated time as an integer tick counter (no float accumulation)."""

from __future__ import annotations


class SimClock:
    """Simulation clock at ``rate_hz``; ``t = tick / rate_hz`` seconds, computed from the tick."""

    def __init__(self, rate_hz: float = 20.0) -> None:
        if not rate_hz > 0.0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.tick = 0

    @property
    def dt(self) -> float:
        """Tick period (s)."""
        return 1.0 / self.rate_hz

    @property
    def t(self) -> float:
        """Simulated time (s) at the current tick."""
        return self.tick / self.rate_hz

    def advance(self, n: int = 1) -> float:
        """Advance ``n`` ticks; returns the new time (s)."""
        if n < 0:
            raise ValueError("cannot advance a negative number of ticks")
        self.tick += n
        return self.t

    def divisor(self, rate_hz: float) -> int:
        """Ticks per period of a sub-rate; ``ValueError`` unless it divides the clock rate."""
        if not rate_hz > 0.0:
            raise ValueError(f"sub-rate must be > 0 Hz, got {rate_hz}")
        ratio = self.rate_hz / rate_hz
        n = round(ratio)
        if n < 1 or abs(ratio - n) > 1e-9 * max(1.0, ratio):
            raise ValueError(
                f"{rate_hz} Hz is not an integer divisor of the {self.rate_hz} Hz clock")
        return n

    def every(self, rate_hz: float) -> bool:
        """True on ticks where a ``rate_hz`` sub-process runs (tick 0 included)."""
        return self.tick % self.divisor(rate_hz) == 0
