"""``ocu-sim replicate``: the seed study's published results beside a simulated run."""

from __future__ import annotations

import argparse
import time

from ocu_server.cli import seed_arg
from ocu_server.experiment.cli import StudyCliError, handle_user_errors
from ocu_server.experiment.executor import add_executor_arguments

__all__ = ["add_replicate_command"]


def _cmd_replicate(args: argparse.Namespace) -> int:
    from ocu_server.experiment.analysis_cli import check_simulated_run
    from ocu_server.experiment.executor import executor_from_args
    from ocu_server.experiment.replicate import replicate
    from ocu_server.experiment.simulated import TLX_MODES

    check_simulated_run(args)
    if args.tlx not in TLX_MODES:
        raise StudyCliError(f"unknown --tlx {args.tlx!r}; choose one of {', '.join(TLX_MODES)}")
    executor = executor_from_args(args) if not args.no_run else None
    t0 = time.monotonic()
    try:
        rep = replicate(args.study, args.participants, seed=args.seed, workers=args.workers,
                        executor=executor,
                        out=args.out, db=args.db, published=args.published, tlx=args.tlx,
                        operator=args.operator, progress=not args.no_progress, run=not args.no_run)
    finally:
        if executor is not None:
            executor.close()
    print(rep.markdown())
    print(f"wrote {args.out}/replication.md and replication.json; wall time "
          f"{time.monotonic() - t0:.1f} s")
    return 0


def add_replicate_command(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``replicate`` to the ``ocu-sim`` subcommands."""
    r = sub.add_parser("replicate", help="run a shipped study with simulated participants and "
                                         "compare with its published results")
    r.add_argument("study", help="shipped study (experiment1) or a study YAML path")
    r.add_argument("--participants", type=int, default=16, metavar="N")
    r.add_argument("--workers", type=int, default=1, metavar="W", help="worker processes")
    add_executor_arguments(r)
    r.add_argument("--seed", type=seed_arg, default=None, metavar="S", help="study seed")
    r.add_argument("--out", required=True, metavar="DIR", help="report directory")
    r.add_argument("--db", default=None, metavar="PATH",
                   help="keep the study in this database (default: a temporary one)")
    r.add_argument("--published", default=None, metavar="FILE.yaml",
                   help="published table (default: <study>_published.yaml beside the study)")
    r.add_argument("--tlx", default="model", metavar="MODE",
                   help="simulated NASA-TLX: model (workload model, default) or none")
    r.add_argument("--operator", default="human", help="simulated operator model")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--no-run", action="store_true",
                   help="run nothing: report from what --db already holds")
    r.set_defaults(func=handle_user_errors(_cmd_replicate))
