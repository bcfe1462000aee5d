"""Cost of the original 40 Hz laser against the default 10 Hz (sim_maze, waypoints operator,
autonomy, AMCL): CPU seconds per simulated second and real-time factor.

    PYTHONPATH=. python benchmarks/bench_laser_rate.py [--sim-s 60]
"""

from __future__ import annotations

import argparse
import time

from ocu_server.arena import load_arena
from ocu_server.sim.laser import LaserConfig
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.runner import make_operator, run_trial


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sim-s", type=float, default=60.0)
    args = ap.parse_args()
    arena = load_arena("sim_maze")
    configs = {"10 Hz laser, 20 Hz sim": TrialConfig(mode="autonomy", switcher="none"),
               "40 Hz laser, 40 Hz sim": TrialConfig(mode="autonomy", switcher="none",
                                                     sim_rate_hz=40.0,
                                                     laser=LaserConfig(rate_hz=40.0))}
    base = None
    for label, cfg in configs.items():
        t0 = time.process_time()
        run_trial(arena, cfg, make_operator("waypoints", arena, 1), 1, max_time_s=args.sim_s)
        cpu = time.process_time() - t0
        base = base or cpu
        print(f"{label}: {cpu:6.2f} s CPU for {args.sim_s:.0f} s simulated = "
              f"{args.sim_s / cpu:5.1f}x real time ({cpu / base:.2f}x the default)")


if __name__ == "__main__":
    main()
