"""Golden trajectories of whole trials, to prove navigation speed-ups change nothing.

A case runs a seeded trial on sim_maze and hashes (SHA-256) the bytes of the per-tick true pose,
velocity, pose estimate and command (float64), so the hash changes if any single bit of the
trajectory does. ``tests/data/nav_golden.json`` holds the hashes recorded with the navigation
code *before* the issue-13 speed-ups; ``test_nav_golden.py`` asserts they are reproduced.

Regenerate (only for a documented numerical change, with the reason in benchmarks/README.md):

    PYTHONPATH=$PWD .venv/bin/python tests/nav_golden.py --write [CASE ...]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

GOLDEN = Path(__file__).parent / "data" / "nav_golden.json"

# name -> (mode, operator, seed, time limit s, switcher, laser noise)
CASES: dict[str, tuple[str, str, int, float, str, bool]] = {
    # the sim_maze autonomy route with AMCL (waypoint operator), whole routes
    "autonomy_seed0": ("autonomy", "waypoints", 0, 900.0, "none", True),
    "autonomy_seed1": ("autonomy", "waypoints", 1, 900.0, "none", True),
    "autonomy_seed2": ("autonomy", "waypoints", 2, 900.0, "none", True),
    # the laser-noise-free route
    "autonomy_clean_seed3": ("autonomy", "waypoints", 3, 900.0, "none", False),
    # the human-operator study trial (mixed initiative with EMICS; HI; RI)
    "human_mi_seed0": ("mi", "human", 0, 900.0, "fuzzy", True),
    "human_mi_seed1": ("mi", "human", 1, 900.0, "fuzzy", True),
    "human_hi_seed0": ("hi", "human", 0, 900.0, "none", True),
    "human_ri_seed0": ("ri", "human", 0, 900.0, "none", True),
    # the first 200 s of two of them (what the test suite runs)
    "autonomy_seed0_200s": ("autonomy", "waypoints", 0, 200.0, "none", True),
    "human_mi_seed0_200s": ("mi", "human", 0, 200.0, "fuzzy", True),
}

FAST_CASES = ("autonomy_seed0_200s", "human_mi_seed0_200s")
"""The cases the test suite runs (200 s of simulated time each, a few s of CPU)."""


def run_case(name: str) -> dict[str, Any]:
    """Run one case; returns its hash, tick count and a few summary figures."""
    from ocu_server.arena import load_arena
    from ocu_server.trial import Trial, TrialConfig
    from ocu_server.trial.runner import make_operator
    from ocu_server.trial.types import Event

    mode, kind, seed, limit, switcher, noise = CASES[name]
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode=mode, switcher=switcher,  # type: ignore[arg-type]
                                     laser_noise=noise, max_time_s=limit), seed=seed)
    op = make_operator(kind, arena, seed)
    rows: list[tuple[float, ...]] = []
    events: list[Event] = []
    while not trial.ended:
        events = trial.step(op.act(trial.snapshot(), events))
        st = trial.body.state
        est = trial.snapshot().pose_estimate
        cmd = trial._cmd
        rows.append((st.pose.x, st.pose.y, st.pose.theta, st.v, st.w,
                     est.x, est.y, est.theta, cmd.v, cmd.w))
    arr = np.asarray(rows, dtype=np.float64)
    s = trial.summary()
    return {"sha256": hashlib.sha256(arr.tobytes()).hexdigest(), "ticks": len(rows),
            "sim_time_s": s["sim_time_s"], "completed": s["completed"],
            "collisions": s["collisions"], "path_length_m": s["path_length_m"],
            "loa_switches": s["loa_switches"]["total"]}


def load() -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = json.loads(GOLDEN.read_text())
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--write", action="store_true", help="update tests/data/nav_golden.json")
    a = ap.parse_args()
    current = load() if GOLDEN.exists() else {}
    bad = 0
    for name in a.cases:
        res = run_case(name)
        old = current.get(name)
        same = old is not None and old["sha256"] == res["sha256"]
        bad += not same
        print(f"{name:22s} {'same' if same else 'DIFFERENT'} {res}", flush=True)
        if a.write:
            current[name] = res
    if a.write:
        GOLDEN.write_text(json.dumps(current, indent=1, sort_keys=True) + "\n")
    sys.exit(1 if bad and not a.write else 0)


if __name__ == "__main__":
    main()
