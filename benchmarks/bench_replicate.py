"""Wall and CPU time of ``ocu-sim replicate`` (experiment 1 on sim_maze, human model).

    PYTHONPATH=. python benchmarks/bench_replicate.py [--participants 2] [--workers 2]

Prints the wall time, trials, simulated seconds and trials per minute. The full check
(16 participants, 2 workers) is ``ocu-sim replicate experiment1 --participants 16 --workers 2``.
"""

from __future__ import annotations

import argparse
import tempfile
import time

from ocu_server.experiment.replicate import replicate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--participants", type=int, default=2)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=11)
    args = ap.parse_args()
    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory() as out:
        rep = replicate("experiment1", args.participants, seed=args.seed, workers=args.workers,
                        out=out, progress=False)
    held = rep.checks
    print(f"replicate experiment1: {args.participants} participants, {rep.trials} trials, "
          f"{args.workers} workers: {rep.wall_s:.1f} s wall "
          f"({rep.trials / max(rep.wall_s, 1e-9) * 60:.1f} trials/min; workers' CPU "
          f"{rep.cpu_s or 0.0:.1f} s, parent CPU {time.process_time() - cpu0:.1f} s); "
          f"{sum(1 for p in held if p.holds)}/{len(held)} "
          "published directions hold")


if __name__ == "__main__":
    main()
