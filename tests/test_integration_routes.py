"""Integration: the robot's own autonomy drives the full sim_maze route (A -> B -> A).

Issue 2's bar: with the laser noise off, autonomy completes the route in >= 9 of 10 seeds without
a collision. With the noise on, the degradation is measured and written to
``test-artifacts/autonomy_routes.json`` (time, recoveries, localisation error).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import pytest

SEEDS = range(10)
NOISY_SEEDS = range(5)
ARTIFACTS = Path(__file__).parents[1] / "test-artifacts"


def _run(args: tuple[int, bool]) -> dict[str, Any]:
    from ocu_server.arena import load_arena
    from ocu_server.trial import TrialConfig
    from ocu_server.trial.runner import make_operator, run_trial

    seed, noise = args
    arena = load_arena("sim_maze")
    res = run_trial(arena, TrialConfig(mode="autonomy", laser_noise=noise),
                    make_operator("waypoints", arena, seed), seed, max_time_s=900.0)
    s = res.summary
    s["noise"] = noise
    s["aborts"] = sum(1 for e in res.events
                      if e.type == "goal_status" and e.data["status"] == "aborted")
    return s


pytestmark = pytest.mark.timeout(2400)  # 15 full routes; ~5 min on an idle 2-core machine


@pytest.fixture(scope="module")
def results() -> list[dict[str, Any]]:
    jobs = [(seed, False) for seed in SEEDS] + [(seed, True) for seed in NOISY_SEEDS]
    with ProcessPoolExecutor(max_workers=min(2, os.cpu_count() or 1)) as pool:
        out = list(pool.map(_run, jobs))
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "autonomy_routes.json").write_text(json.dumps(out, indent=1))
    return out


def test_autonomy_completes_sim_maze_route_without_noise(results: list[dict[str, Any]]) -> None:
    clean = [r for r in results if not r["noise"]]
    ok = [r for r in clean if r["completed"] and r["collisions"] == 0]
    assert len(ok) >= 9, [(r["seed"], r["completed"], r["collisions"]) for r in clean]
    for r in ok:
        assert len(r["leg_times_s"]) == 2
        assert r["localisation_error_m"]["mean"] < 0.1


def test_noise_degrades_autonomy_measurably(results: list[dict[str, Any]]) -> None:
    clean = [r for r in results if not r["noise"]]
    noisy = [r for r in results if r["noise"]]

    def mean(rows: list[dict[str, Any]], key: str) -> float:
        vals = [r[key] for r in rows if r["completed"]]
        return sum(vals) / max(len(vals), 1)

    # Inside the noise region the robot's local costmap fills with phantom obstacles: it
    # stalls, backs off and recovers, so the route takes longer and localisation is worse.
    assert mean(noisy, "sim_time_s") > mean(clean, "sim_time_s")
    loc_clean = sum(r["localisation_error_m"]["max"] for r in clean) / len(clean)
    loc_noisy = sum(r["localisation_error_m"]["max"] for r in noisy) / len(noisy)
    assert loc_noisy > loc_clean
