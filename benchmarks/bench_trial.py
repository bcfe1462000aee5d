"""Per-component tick cost and the headless real-time factor of a full sim_maze route.

Run: ``.venv/bin/python benchmarks/bench_trial.py [--seeds N]``. Prints medians; no assertions
(the targets are >= 20x real time on one core, aiming at >= 100x).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator, run_trial


def _median_ms(fn: Callable[[], object], n: int = 200) -> float:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        samples.append((time.perf_counter() - t0) * 1000.0)
    return statistics.median(samples)


def components() -> None:
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy"), seed=0)
    trial.step()
    wp = arena.scenario.waypoints[arena.scenario.route[1]]
    trial.set_goal(0.0, Pose2D(wp.x, wp.y, wp.theta))
    for _ in range(40):
        trial.step()
    st = trial.body.state
    scan = trial.snapshot().scan
    assert scan is not None and trial.localiser is not None
    angles = trial.config.laser.angles()
    mount = (trial.config.laser.mount_x, trial.config.laser.mount_y)
    odom = trial._odometry.update(st.pose)
    rows = {
        "laser scan (1081 beams)": _median_ms(lambda: trial.laser.scan(st.pose)),
        "particle filter update": _median_ms(
            lambda: trial.localiser.update(odom, scan.ranges), n=50),  # type: ignore[union-attr]
        "expert navigator tick": _median_ms(
            lambda: trial.expert.update(trial.t, st.pose, st.v, st.w, None)),
        "autonomy navigator tick": _median_ms(
            lambda: trial.autonomy.update(trial.t, st.pose, st.v, st.w,
                                          (scan.ranges, angles, mount))),
        "full trial tick (mean over ticks)": _median_ms(trial.step, n=400),
    }
    print("component                           median ms")
    for name, ms in rows.items():
        print(f"  {name:34s} {ms:8.3f}")


def route(seeds: int) -> None:
    arena = load_arena("sim_maze")
    rtfs, walls = [], []
    for seed in range(seeds):
        res = run_trial(arena, TrialConfig(mode="autonomy"), make_operator("waypoints", arena, seed),
                        seed)
        s = res.summary
        rtfs.append(s["real_time_factor"])
        walls.append(s["wall_time_s"])
        print(f"  seed {seed}: completed={s['completed']} sim {s['sim_time_s']:.1f} s "
              f"wall {s['wall_time_s']:.2f} s -> {s['real_time_factor']:.1f}x real time")
    print(f"sim_maze route, autonomy: median real-time factor {statistics.median(rtfs):.1f}x "
          f"(median wall {statistics.median(walls):.2f} s)")


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args()
    components()
    route(a.seeds)
