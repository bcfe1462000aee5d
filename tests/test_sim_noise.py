"""Laser noise model and the noise-region tracker."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from ocu_server.sim.noise import TRIGGER_SOURCE, LaserNoise, NoiseRegionTracker


@dataclass(frozen=True)
class Box:
    name: str
    x0: float
    x1: float
    sigma_factor: float = 0.2
    max_duration_s: float | None = 30.0

    def contains(self, x: float, y: float) -> bool:
        return self.x0 <= x <= self.x1


def test_noise_sigma_is_proportional_to_range() -> None:
    rng = np.random.default_rng(0)
    r = np.full(200_000, 2.0)
    out = LaserNoise(sigma_factor=0.2).apply(r, rng, 0.02, 30.0)
    assert out.mean() == pytest.approx(2.0, abs=0.005)
    assert out.std() == pytest.approx(0.4, rel=0.01)
    assert np.all(r == 2.0)  # input untouched


def test_noise_clipping_and_no_return() -> None:
    rng = np.random.default_rng(1)
    r = np.concatenate((np.full(1000, 0.05), np.full(1000, 25.0), np.full(50, 30.0)))
    out = LaserNoise(sigma_factor=1.0).apply(r, rng, 0.02, 30.0)
    assert out.min() >= 0.02 and out.max() <= 30.0
    assert np.any(out[:1000] == 0.02)  # clipped at range_min
    assert np.all(out[-50:] == 30.0)
    zero = LaserNoise(sigma_factor=0.0).apply(r, rng, 0.02, 30.0)
    assert np.array_equal(zero, r)


def test_noise_is_deterministic_per_generator() -> None:
    r = np.linspace(0.1, 10.0, 1081)
    a = LaserNoise().apply(r, np.random.default_rng(7), 0.02, 30.0)
    b = LaserNoise().apply(r, np.random.default_rng(7), 0.02, 30.0)
    assert np.array_equal(a, b)


def test_region_active_inside_for_at_most_max_duration() -> None:
    tr = NoiseRegionTracker([Box("N1", 5.0, 10.0, 0.2, 30.0)])
    assert tr.update(0.0, 0.0, 0.0) == []
    ev = tr.update(1.0, 6.0, 0.0)
    assert [(e.source, e.active, e.t) for e in ev] == [("N1", True, 1.0)]
    assert tr.active and tr.sigma_factor() == 0.2
    assert tr.noise() == LaserNoise(sigma_factor=0.2)
    ev = tr.update(11.0, 11.0, 0.0)  # leaves
    assert [(e.source, e.active) for e in ev] == [("N1", False)]
    assert tr.noise() is None and tr.sigma_factor() == 0.0
    ev = tr.update(20.0, 7.0, 0.0)  # re-enters within the window: active again
    assert [(e.source, e.active) for e in ev] == [("N1", True)]
    assert tr.update(30.9, 7.0, 0.0) == []
    assert tr.sigma_factor(31.0) == 0.0  # the window ends at first entry + 30 s
    ev = tr.update(31.0, 7.0, 0.0)  # 30 s after the FIRST entry
    assert [(e.source, e.active, e.t) for e in ev] == [("N1", False, 31.0)]
    tr.update(40.0, 0.0, 0.0)
    assert tr.update(50.0, 7.0, 0.0) == []  # never again this trial
    # a new tracker (new trial) re-arms it
    assert NoiseRegionTracker([Box("N1", 5.0, 10.0)]).update(0.0, 7.0, 0.0)[0].active


def test_region_without_time_limit_and_overlap_max_sigma() -> None:
    tr = NoiseRegionTracker([Box("A", 0.0, 10.0, 0.1, None), Box("B", 5.0, 6.0, 0.3, 1.0)])
    tr.update(0.0, 1.0, 0.0)
    assert tr.sigma_factor() == 0.1
    tr.update(1.0, 5.5, 0.0)
    assert tr.sigma_factor() == 0.3 and set(tr.active_sources) == {"A", "B"}
    tr.update(2.5, 5.5, 0.0)
    assert tr.sigma_factor() == 0.1
    tr.update(1000.0, 9.0, 0.0)
    assert tr.active_sources == ("A",)


def test_external_trigger() -> None:
    tr = NoiseRegionTracker([])
    tr.trigger(2.0, 5.0, 0.4)
    ev = tr.update(2.0, 0.0, 0.0)
    assert [(e.source, e.active, e.sigma_factor) for e in ev] == [(TRIGGER_SOURCE, True, 0.4)]
    assert tr.update(6.9, 0.0, 0.0) == []
    ev = tr.update(7.0, 0.0, 0.0)
    assert [(e.source, e.active) for e in ev] == [(TRIGGER_SOURCE, False)]
    tr.trigger(8.0, 1.0, 0.2)
    assert tr.sigma_factor(8.0) == 0.2  # queried at t: the trigger counts before any update
    (tr_on,) = tr.update(8.5, 0.0, 0.0)
    assert tr_on.active
    assert dict(**tr_on) == {"source": TRIGGER_SOURCE, "active": True, "sigma_factor": 0.2}
    assert tr_on.as_event() == dict(**tr_on)
    assert tr.sigma_factor(9.0) == 0.0  # expired at 9.0 even before the next update
    assert tr.noise(8.7) == LaserNoise(0.2)
    with pytest.raises(ValueError):
        tr.trigger(9.0, -1.0)
    with pytest.raises(ValueError):
        LaserNoise(-0.1)


@dataclass(frozen=True)
class TriggeredBox(Box):
    trigger: str = "first_entry"


def _on_times(tracker: NoiseRegionTracker, path: list[tuple[float, float, int]]) -> list[float]:
    on = []
    for t, x, leg in path:
        tracker.update(t, x, 0.0, leg=leg)
        if tracker.active:
            on.append(t)
    return on


def _two_legs() -> list[tuple[float, float, int]]:
    # leg 1 crosses x in [0, 1] during t in [10, 20]; leg 2 crosses it again during [60, 70]
    path = []
    for i in range(800):
        t = i * 0.1
        x = (t - 10.0) / 10.0 if t < 40 else (70.0 - t) / 10.0
        path.append((round(t, 6), x, 1 if t < 40 else 2))
    return path


def test_each_leg_noise_hits_both_legs() -> None:
    box = TriggeredBox("n", 0.0, 1.0, max_duration_s=30.0, trigger="each_leg")
    on = _on_times(NoiseRegionTracker([box]), _two_legs())
    assert any(t < 40 for t in on) and any(t > 40 for t in on)


def test_first_entry_noise_hits_only_the_first_leg() -> None:
    box = TriggeredBox("n", 0.0, 1.0, max_duration_s=30.0, trigger="first_entry")
    on = _on_times(NoiseRegionTracker([box]), _two_legs())
    assert on and all(t < 40 for t in on)


def test_each_entry_rearms_on_reentry_and_window_limits() -> None:
    box = TriggeredBox("n", 0.0, 1.0, max_duration_s=2.0, trigger="each_entry")
    tr = NoiseRegionTracker([box])
    path = [(0.0, 0.5, 0), (1.0, 0.5, 0), (2.5, 0.5, 0), (3.0, 5.0, 0), (4.0, 0.5, 0)]
    states = []
    for t, x, leg in path:
        tr.update(t, x, 0.0, leg=leg)
        states.append(tr.active)
    assert states == [True, True, False, False, True]
