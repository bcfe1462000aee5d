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

from ocu_server.geometry import Twist2D
from ocu_server.switching import Emics, LoaMux, ThresholdSwitcher, default_engine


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
    for name, us in results.items():
        print(f"{name:32s} {us:8.2f} µs/call (median of 7)")


if __name__ == "__main__":
    main()
