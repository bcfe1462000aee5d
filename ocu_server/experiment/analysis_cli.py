"""``ocu-sim batch``, ``ocu-sim analyze`` and ``ocu-sim fit``.

The lead's ``ocu_server/cli.py`` calls :func:`add_analysis_commands(subparsers)` next to
``add_study_commands``; user errors raise
:class:`~ocu_server.experiment.cli.StudyCliError` (one line, exit 2).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ocu_server.experiment.cli import StudyCliError, handle_user_errors

__all__ = ["add_analysis_commands"]


def _db_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", metavar="PATH", default=None,
                   help="experiment database (default: the user data dir, ocu-sim.sqlite3)")


def _db_path(args: argparse.Namespace) -> Path:
    from ocu_server.experiment.store import default_db_path

    return Path(args.db).expanduser() if args.db else default_db_path()




def _cmd_batch(args: argparse.Namespace) -> int:
    from ocu_server.experiment.batch import ProgressBar, run_batch
    from ocu_server.experiment.study import load_study
    from ocu_server.trial.runner import OPERATOR_KINDS

    if args.participants < 1:
        raise StudyCliError(f"--participants must be >= 1, got {args.participants}")
    if args.workers < 1:
        raise StudyCliError(f"--workers must be >= 1, got {args.workers}")
    if args.operator not in OPERATOR_KINDS:
        raise StudyCliError(f"unknown operator {args.operator!r}; choose one of "
                            f"{', '.join(OPERATOR_KINDS)}")
    definition = load_study(args.study)
    bar = None if args.no_progress else ProgressBar(args.participants, "batch")
    try:
        res = run_batch(_db_path(args), definition, args.participants, seed=args.seed,
                        workers=args.workers, operator=args.operator, prefix=args.prefix,
                        progress=bar, tlx=args.tlx)
    finally:
        if bar is not None:
            bar.close()
    rate = res.trials / max(res.wall_s, 1e-9) * 60.0
    print(f"study {res.study}: {len(res.participants)} participant(s), {res.trials} trial(s) "
          f"in {res.wall_s:.1f} s wall ({rate:.1f} trials/min), {res.cpu_s:.1f} s CPU, "
          f"{res.sim_time_s:.0f} s simulated -> {res.db}")
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from ocu_server.experiment.metrics import (
        analysis_records,
        study_metrics,
        tlx_note,
        write_metric_definitions,
    )
    from ocu_server.experiment.report import analyze_to_dir
    from ocu_server.experiment.store import Store

    with Store(_db_path(args)) as store:
        store.get_study(args.study)
        rows = study_metrics(store, args.study)
        records = analysis_records(rows, include_baseline=not args.no_baseline)
    print(tlx_note(rows))  # modelled, questionnaire or missing: say which
    if not records:
        raise StudyCliError(f"study {args.study!r} has no completed trials to analyse")
    metrics = None
    if args.metrics:
        metrics = [m for part in args.metrics for m in part.split(",") if m]
        known = {r["metric"] for r in records}
        bad = [m for m in metrics if m not in known]
        if bad:
            raise StudyCliError(f"no data for metric(s) {', '.join(bad)}; known: "
                                f"{', '.join(sorted(known))}")
    out = Path(args.out) if args.out else Path(f"analysis_{args.study}")
    _, paths = analyze_to_dir(records, out, metrics=metrics, title=f"Study {args.study}")
    paths["definitions"] = write_metric_definitions(
        out / "definitions.md", metrics or sorted({r["metric"] for r in records}))
    for key in sorted(paths):
        print(paths[key])
    return 0


def _cmd_fit(args: argparse.Namespace) -> int:
    from ocu_server.experiment.executor import default_executor
    from ocu_server.experiment.fit import fit_study, parse_grid, write_heatmap
    from ocu_server.experiment.store import Store

    if not args.window > 0:
        raise StudyCliError(f"--window must be > 0 s, got {args.window}")
    if args.penalty < 0:
        raise StudyCliError(f"--penalty must be >= 0, got {args.penalty}")
    grid = parse_grid(args.grid)
    if len(grid) > 2:
        raise StudyCliError("--grid takes one or two parameters (a heat map is 2-D)")
    ex = default_executor(args.workers)
    try:
        with Store(_db_path(args)) as store:
            res = fit_study(store, args.study, grid, args.window, args.penalty,
                            args.switcher, ex)
    finally:
        ex.close()
    out = Path(args.out) if args.out else Path(f"fit_{args.study}.png")
    write_heatmap(res, out, f"{args.study} {args.switcher} fit")
    best = ", ".join(f"{k}={v:g}" for k, v in res.best.items())
    if args.json:
        print(json.dumps({"best": res.best, "cost": res.best_cost, "trials": res.trials,
                          "heatmap": str(out)}))
    else:
        print(f"best {best}: cost {res.best_cost:.3f} s over {res.trials} HI trial(s); "
              f"heat map {out}")
    return 0


def add_analysis_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``batch``, ``analyze`` and ``fit`` to the ``ocu-sim`` subcommands."""
    b = sub.add_parser("batch", help="run a study with simulated participants, in parallel")
    b.add_argument("--study", required=True, metavar="FILE.yaml", help="study definition")
    b.add_argument("--participants", type=int, required=True, metavar="N")
    b.add_argument("--workers", type=int, default=1, metavar="W", help="worker processes")
    b.add_argument("--seed", type=int, default=None, metavar="S",
                   help="study seed (trials and population draws; default: the file's)")
    b.add_argument("--operator", default="human", help="simulated operator model")
    b.add_argument("--prefix", default="SIM", help="participant code prefix")
    b.add_argument("--tlx", choices=["model", "none"], default="model",
                   help="simulated NASA-TLX: the workload model (default) or none (missing)")
    b.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    _db_arg(b)
    b.set_defaults(func=handle_user_errors(_cmd_batch))
    a = sub.add_parser("analyze", help="statistics, tables, plots and an HTML report")
    a.add_argument("study")
    a.add_argument("--metrics", nargs="+", default=None, metavar="METRIC",
                   help="metrics to analyse (space- or comma-separated; default: all)")
    a.add_argument("--out", default=None, metavar="DIR", help="default: analysis_<STUDY>")
    a.add_argument("--no-baseline", action="store_true", help="leave out baseline trials")
    _db_arg(a)
    a.set_defaults(func=handle_user_errors(_cmd_analyze))
    f = sub.add_parser("fit", help="fit switcher parameters to the operators' HI switches")
    f.add_argument("study")
    f.add_argument("--grid", required=True,
                   help="e.g. alpha=0.02:0.1:0.01,threshold=0.05:0.09:0.005 (stop included)")
    f.add_argument("--window", type=float, required=True, metavar="S",
                   help="match window around an operator switch (s)")
    f.add_argument("--penalty", type=float, required=True, metavar="P",
                   help="cost of a prediction outside every window (s)")
    f.add_argument("--switcher", choices=["fuzzy", "threshold"], default="fuzzy")
    f.add_argument("--workers", type=int, default=1, metavar="W")
    f.add_argument("--out", default=None, metavar="FILE.png", help="default: fit_<STUDY>.png")
    f.add_argument("--json", action="store_true")
    _db_arg(f)
    f.set_defaults(func=handle_user_errors(_cmd_fit))
