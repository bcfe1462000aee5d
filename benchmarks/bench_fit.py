"""Benchmark: ``fit`` of the fuzzy switcher (EMICS) over a 9 x 9 grid on 48 logged trials.

Takes the completed trials of a study database (default: the one ``bench_batch.py --db``
keeps; all control modes, so 16 participants x HI/MI/RI = 48 trials). If the study has fewer
than ``--trials``, the fit runs on the distinct ones and the figures are extrapolated linearly
(said so in the output; trials are NOT repeated, since the replay's memo would make repeats
nearly free and flatter the figure). Prints wall and CPU time (driver + worker processes)
of ``fit_trials`` and a hash of its cost array (``--save-cost`` keeps it), and the cost of the
switcher's per-tick decision path on a few grid points for comparison; checks that both give
the same switch times there.

    .venv/bin/python benchmarks/bench_fit.py --db B.sqlite3 [--study bench] [--workers 2]
        [--executor process|ray] [--save-cost C.npy]
"""

from __future__ import annotations

import argparse
import hashlib
import resource
import time

import numpy as np

from ocu_server.experiment.executor import make_executor
from ocu_server.experiment.fit import _config_with, fit_trials, grid_points, parse_grid
from ocu_server.experiment.replay import run_switcher, switch_times

GRID = "alpha=0.02:0.1:0.01,lockout_s=2:18:2"


def _children_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--db", required=True)
    ap.add_argument("--study", default="bench")
    ap.add_argument("--trials", type=int, default=48)
    ap.add_argument("--grid", default=GRID)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executor", choices=["process", "ray"], default="process")
    ap.add_argument("--compare-points", type=int, default=2,
                    help="grid points to also replay through the per-tick decision path")
    ap.add_argument("--save-cost", default=None, metavar="NPY",
                    help="also save the cost array (.npy) to compare runs bit for bit")
    args = ap.parse_args()
    from ocu_server.experiment.fit import study_fit_trials
    from ocu_server.experiment.store import Store  # here: the spawned workers re-import this
    #                                               file, and `ocu-sim fit` imports no store

    with Store(args.db) as store:
        have = study_fit_trials(store, args.study, "fuzzy", modes=("hi", "mi", "ri"))
    if not have:
        raise SystemExit(f"no completed trials in study {args.study!r} of {args.db}")
    trials = have[: args.trials]
    scale = args.trials / len(trials)
    ticks = sum(len(t.inputs.at_rate(t.base.rate_hz)[0]) for t in trials)
    grid = parse_grid(args.grid)
    npts = len(grid_points(grid))
    ex = make_executor(args.executor, args.workers)
    cpu0, ch0, t0 = time.process_time(), _children_cpu(), time.monotonic()
    try:
        res = fit_trials(trials, grid, window=3.0, penalty=5.0, executor=ex)
    finally:
        ex.close()
    wall = time.monotonic() - t0
    cpu = time.process_time() - cpu0 + _children_cpu() - ch0
    print(f"fit {'x'.join(str(len(v)) for v in grid.values())} grid ({npts} points) on "
          f"{len(trials)} trials, {ticks} switcher ticks each point, {args.executor} "
          f"x{args.workers}: wall {wall:.1f} s, CPU {cpu:.1f} s "
          f"({cpu / (npts * ticks) * 1e6:.2f} us CPU per switcher tick); best {res.best}, "
          f"cost {res.best_cost:.2f}")
    print(f"cost array sha256 {hashlib.sha256(res.cost.tobytes()).hexdigest()[:16]}")
    if args.save_cost:
        np.save(args.save_cost, res.cost)
    if scale != 1.0:
        print(f"EXTRAPOLATED to {args.trials} trials (linear): wall {wall * scale:.0f} s, "
              f"CPU {cpu * scale:.0f} s ({cpu * scale / max(args.workers, 1):.0f} s wall on "
              f"{args.workers} idle cores)")
    pts = grid_points(grid)[:: max(1, npts // max(args.compare_points, 1))][:args.compare_points]
    slow = fast = 0.0
    for p in pts:
        for tr in trials:
            cfg = _config_with(tr.base, p)
            a = time.process_time()
            full = run_switcher(tr.inputs, cfg, keep_decisions=True)
            b = time.process_time()
            quick = switch_times(tr.inputs, cfg)
            c = time.process_time()
            assert quick == full.predicted_switch_times, (p, tr.label)
            slow, fast = slow + b - a, fast + c - b
    if pts:
        print(f"per-tick decision path vs fit's replay loop on {len(pts)} point(s) x "
              f"{len(trials)} trials: {slow:.2f} s vs {fast:.2f} s CPU "
              f"({slow / max(fast, 1e-9):.1f}x), same switch times")


if __name__ == "__main__":
    main()
