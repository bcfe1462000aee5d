"""Golden trajectories of whole trials, to prove navigation speed-ups change nothing.

A case runs a seeded trial on sim_maze and hashes (SHA-256) the bytes of the per-tick true pose,
velocity, pose estimate and command (float64), so the hash changes if any single bit of the
trajectory does. ``tests/data/nav_golden.json`` holds the hashes recorded with the navigation
code *before* the issue-13 speed-ups; ``test_nav_golden.py`` asserts they are reproduced.

Hashes are per platform (CPU, numerical libraries, libc: see ``golden_platform.py``): a case
keeps the hash of each platform it was recorded on.

    PYTHONPATH=$PWD .venv/bin/python tests/nav_golden.py                  # check
    PYTHONPATH=$PWD .venv/bin/python tests/nav_golden.py --add-platform   # this platform's
        # hashes beside the others, for cases whose behaviour summary is unchanged (no code
        # change: a new CPU or library release)
    PYTHONPATH=$PWD .venv/bin/python tests/nav_golden.py --write [CASE ...]
        # re-record (only for a documented numerical change, reason in benchmarks/README.md):
        # the other platforms' hashes are dropped, they no longer hold
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from golden_platform import accepted, add_variant, fingerprint, known_platform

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


def summary(entry: dict[str, Any]) -> dict[str, Any]:
    """A case's behaviour figures (everything but the hashes)."""
    return {k: v for k, v in entry.items() if k not in ("sha256", "platform", "variants")}


def check(name: str, got: dict[str, Any], want: dict[str, Any] | None) -> str:
    """``same`` (a recorded hash), ``unknown platform`` (same summary, no hash of this
    platform recorded) or what differs."""
    if want is None:
        return "not recorded"
    if summary(got) != summary(want):
        return f"DIFFERENT behaviour: want {summary(want)}"
    if any(h == got["sha256"] for h, _ in accepted(want)):
        return "same"
    if known_platform(want, fingerprint()):
        return "DIFFERENT bits on a recorded platform"
    return "unknown platform"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("cases", nargs="*", default=list(CASES))
    ap.add_argument("--write", action="store_true",
                    help="re-record tests/data/nav_golden.json (drops other platforms' hashes)")
    ap.add_argument("--add-platform", action="store_true",
                    help="add this platform's hash to cases whose behaviour is unchanged")
    a = ap.parse_args()
    current = load() if GOLDEN.exists() else {}
    here = fingerprint()
    bad = 0
    for name in a.cases:
        res = run_case(name)
        old = current.get(name)
        verdict = check(name, res, old)
        bad += verdict != "same"
        print(f"{name:22s} {verdict} {res}", flush=True)
        if a.write:
            current[name] = {**res, "platform": here}
        elif a.add_platform and old is not None and verdict == "unknown platform":
            add_variant(old, res["sha256"], here)
    if a.write or a.add_platform:
        GOLDEN.write_text(json.dumps(current, indent=1, sort_keys=True) + "\n")
    sys.exit(1 if bad and not (a.write or a.add_platform) else 0)


if __name__ == "__main__":
    main()
