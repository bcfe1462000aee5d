"""Laser noise (the 'degrading factor') and the tracker deciding when it is active.

Times are simulated seconds; positions world-frame metres.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class LaserNoise:
    """Additive Gaussian range noise, per beam sigma = ``sigma_factor`` * range (m).

    Results are clipped to [range_min, range_max]; beams without a return (at range_max)
    stay at range_max. ``LaserNoise(0.2)`` or ``LaserNoise(sigma_factor=0.2)``.
    """

    sigma_factor: float = 0.2

    def __post_init__(self) -> None:
        if not (0.0 <= self.sigma_factor <= 10.0):
            raise ValueError(f"sigma_factor must be in [0, 10], got {self.sigma_factor}")

    def apply(self, ranges: FloatArray, rng: np.random.Generator, range_min: float,
              range_max: float) -> FloatArray:
        """A noisy copy of ``ranges`` (m). Draws exactly one normal per beam."""
        r = np.asarray(ranges, dtype=np.float64)
        z = rng.standard_normal(r.shape)
        no_return = r >= range_max
        out = np.clip(r + z * (self.sigma_factor * r), range_min, range_max)
        out[no_return] = range_max
        return out


class NoiseRegion(Protocol):
    """What the tracker needs from a noise region (e.g. an arena scenario region)."""

    @property
    def name(self) -> str: ...

    @property
    def sigma_factor(self) -> float: ...

    @property
    def max_duration_s(self) -> float | None: ...

    def contains(self, x: float, y: float) -> bool: ...


def _trigger_of(region: NoiseRegion) -> str:
    """A region's trigger (``each_entry`` | ``first_entry`` | ``each_leg``); regions without
    the attribute behave as ``first_entry``."""
    return str(getattr(region, "trigger", "first_entry"))


@dataclass(frozen=True, slots=True)
class NoiseTransition:
    """Noise switching on or off for one source (a region name or ``TRIGGER_SOURCE``).

    Also usable as keyword arguments for event logging, without ``t``:
    ``emit(tr.t, "noise", **tr)`` passes ``source``, ``active`` and ``sigma_factor``.
    """

    t: float
    source: str
    active: bool
    sigma_factor: float

    def keys(self) -> tuple[str, ...]:
        return ("source", "active", "sigma_factor")

    def __getitem__(self, key: str) -> str | bool | float:
        if key not in self.keys():
            raise KeyError(key)
        value: str | bool | float = getattr(self, key)
        return value

    def as_event(self) -> dict[str, str | bool | float]:
        """The event payload (source, active, sigma_factor)."""
        return {k: self[k] for k in self.keys()}


TRIGGER_SOURCE = "trigger"


class NoiseRegionTracker:
    """Per-trial tracker of which noise sources are active (create a new one per trial).

    A region is active while the robot is inside it and less than ``max_duration_s`` has passed
    since the region was last *armed* (``None`` = no time limit). The region's ``trigger`` says
    what arms it: ``first_entry`` = the first entry of the trial (after the window it never
    activates again); ``each_entry`` = every entry (after leaving it); ``each_leg`` = the first
    entry on each route leg (``leg`` passed to :meth:`update`, e.g. the index of the next route
    waypoint). An experimenter ``trigger`` adds a timed noise period independent of position.
    When several sources are active the largest sigma factor applies.
    """

    def __init__(self, regions: Sequence[NoiseRegion] = ()) -> None:
        self._regions = list(regions)
        self._first_entry: dict[str, float] = {}  # region -> when it was last armed (s)
        self._armed_key: dict[str, int] = {}       # region -> the entry count / leg it was armed on
        self._inside: set[str] = set()
        self._entries: dict[str, int] = {}
        self._active: dict[str, float] = {}  # source -> sigma factor of active sources
        self._trigger_end: float | None = None
        self._trigger_sigma = 0.0
        self._pending: list[NoiseTransition] = []

    def trigger(self, t: float, duration_s: float, sigma_factor: float = 0.2) -> None:
        """Start (or restart) an externally triggered noise period at ``t`` for ``duration_s``."""
        if duration_s < 0.0 or sigma_factor < 0.0:
            raise ValueError("duration_s and sigma_factor must be >= 0")
        if TRIGGER_SOURCE in self._active and self._trigger_sigma != sigma_factor:
            # sigma changed: report off + on so the log shows the new level
            del self._active[TRIGGER_SOURCE]
            self._pending.append(NoiseTransition(t, TRIGGER_SOURCE, False, self._trigger_sigma))
        self._trigger_end = t + duration_s
        self._trigger_sigma = sigma_factor

    def update(self, t: float, x: float, y: float, leg: int = 0) -> list[NoiseTransition]:
        """Update with the robot's true position at time ``t`` on route leg ``leg``; returns
        on/off transitions."""
        out = self._pending
        self._pending = []
        want: dict[str, float] = {}
        inside_now: set[str] = set()
        for reg in self._regions:
            if not reg.contains(x, y):
                continue
            inside_now.add(reg.name)
            if reg.name not in self._inside:
                self._entries[reg.name] = self._entries.get(reg.name, 0) + 1
            trig = _trigger_of(reg)
            key = (0 if trig == "first_entry" else
                   self._entries[reg.name] if trig == "each_entry" else int(leg))
            if self._armed_key.get(reg.name) != key:
                self._armed_key[reg.name] = key
                self._first_entry[reg.name] = t
            t0 = self._first_entry[reg.name]
            limit = reg.max_duration_s
            if limit is None or t - t0 < limit:
                want[reg.name] = reg.sigma_factor
        if self._trigger_end is not None:
            if t < self._trigger_end:
                want[TRIGGER_SOURCE] = self._trigger_sigma
            else:
                self._trigger_end = None
        self._inside = inside_now
        for src, k in self._active.items():
            if src not in want:
                out.append(NoiseTransition(t, src, False, k))
        for src, k in want.items():
            if src not in self._active:
                out.append(NoiseTransition(t, src, True, k))
        self._active = want
        return out

    @property
    def active_sources(self) -> tuple[str, ...]:
        return tuple(self._active)

    @property
    def active(self) -> bool:
        return bool(self._active)

    def sigma_factor(self, t: float | None = None) -> float:
        """Sigma factor in force (0 when no noise is active).

        Regions count as of the last :meth:`update`; with ``t`` (s) given, a trigger period or
        a region window that has expired by ``t`` no longer counts.
        """
        if not self._active and self._trigger_end is None:
            return 0.0  # (what the general case gives: nothing to count)
        active = dict(self._active)
        if t is not None:
            for reg in self._regions:
                t0 = self._first_entry.get(reg.name)
                lim = reg.max_duration_s
                if reg.name in active and t0 is not None and lim is not None and t - t0 >= lim:
                    del active[reg.name]
            if self._trigger_end is not None and t < self._trigger_end:
                active[TRIGGER_SOURCE] = self._trigger_sigma
            else:
                active.pop(TRIGGER_SOURCE, None)
        return max(active.values(), default=0.0)

    def noise(self, t: float | None = None) -> LaserNoise | None:
        """The noise model in force (see :meth:`sigma_factor`), or None."""
        k = self.sigma_factor(t)
        return LaserNoise(sigma_factor=k) if k > 0.0 and math.isfinite(k) else None
