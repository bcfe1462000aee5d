"""Median per-call cost of the switching layer.

Run: ``.venv/bin/python benchmarks/bench_switching.py`` (from the repository root).
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.switching import Emics, Loa, LoaMux, ThresholdSwitcher, default_engine
from ocu_server.switching.switchers import REGISTRY, SwitcherInput, build_switcher
from ocu_server.trial.config import TrialConfig


def median_us(fn: Callable[[int], object], n: int, repeats: int = 7) -> float:
    """Median over ``repeats`` runs of the mean per-call time (µs) of n calls."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for k in range(n):
            fn(k)
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs)


def main() -> None:
    rng = np.random.default_rng(0)
    errs = rng.uniform(0.0, 0.1, 4096).tolist()
    speeds = rng.uniform(-0.4, 0.4, 4096).tolist()
    eng = default_engine()
    em = Emics()
    th = ThresholdSwitcher()
    mux = LoaMux("mi")
    a, b = Twist2D(0.2, 0.1), Twist2D(0.3, 0.0)
    results = {
        "FuzzyEngine.evaluate": median_us(
            lambda k: eng.evaluate(error=errs[k & 4095], speed=speeds[k & 4095]), 2000),
        "FuzzyEngine.evaluate_detailed": median_us(
            lambda k: eng.evaluate_detailed(error=errs[k & 4095], speed=speeds[k & 4095]), 2000),
        "Emics.update (goal active)": median_us(
            lambda k: em.update(errs[k & 4095] + speeds[k & 4095], speeds[k & 4095], True), 2000),
        "Emics.update (gated)": median_us(lambda k: em.update(0.1, 0.0, False), 20000),
        "ThresholdSwitcher.update": median_us(
            lambda k: th.update(errs[k & 4095], 0.0, True), 20000),
        "LoaMux.select": median_us(lambda k: mux.select(a, b), 20000),
    }
    # Every registered switcher through the one protocol (Switcher.step), goal active, no
    # lockout (huge lockout avoided by lockout_s = 0 so each tick evaluates its rules).
    cfg = TrialConfig()
    inputs = [SwitcherInput(0.2 * k, errs[k] + max(speeds[k], 0.0), max(speeds[k], 0.0), True,
                            Loa.TELEOPERATION if k % 2 else Loa.AUTONOMY,
                            30.0 * (k % 3 == 0), 0.3 + 0.5 * (k % 5 == 0))
              for k in range(4096)]
    for name, spec in REGISTRY.items():
        conf = getattr(cfg, spec.config_field).model_copy(update={"lockout_s": 0.0})
        sw = build_switcher(name, conf)
        for k in range(32):  # past the warm-up
            sw.step(inputs[k])

        def tick(k: int, sw: object = sw) -> None:
            sw.step(inputs[k & 4095])  # type: ignore[attr-defined]
            sw.take_events()  # type: ignore[attr-defined]

        results[f"{name}.step (per tick)"] = median_us(tick, 2000)
    # Intent (BOIR) per update on sim_maze's candidates, and the one-off distance fields.
    from ocu_server.arena import load_arena
    from ocu_server.intent.boir import Goal, IntentEstimator
    from ocu_server.nav.costmap import StaticCostmap

    arena = load_arena("sim_maze")
    sc = arena.scenario
    goals = [Goal(n, p.x, p.y) for n, p in [*sc.waypoints.items(), *sc.intent_goals.items()]]
    t0 = time.perf_counter()
    est = IntentEstimator(goals, StaticCostmap.from_map(arena.static_map, cfg.expert.costmap),
                          cfg.intent)
    setup_ms = (time.perf_counter() - t0) * 1e3
    poses = [Pose2D(-3.9 + 0.001 * k, 6.0 - 0.002 * k, 1.0) for k in range(4096)]
    results[f"IntentEstimator.update ({len(goals)} goals)"] = median_us(
        lambda k: est.update(poses[k & 4095]), 2000)
    for name, us in results.items():
        print(f"{name:40s} {us:8.2f} µs/call (median of 7)")
    print(f"{'IntentEstimator setup (distance fields)':40s} {setup_ms:8.1f} ms (once per trial)")


if __name__ == "__main__":
    main()
