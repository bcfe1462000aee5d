"""``ocu-sim study create|status|register|run``, ``ocu-sim metrics``, ``ocu-sim export``.

The lead's ``ocu_server/cli.py`` calls :func:`add_study_commands(subparsers)`; each command's
``func(args) -> int`` returns 0, and every user error raises :class:`StudyCliError` whose
``str()`` is one line (print ``ocu-sim: error: <msg>``, exit 2).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from ocu_server.experiment.errors import StudyError

__all__ = ["StudyCliError", "add_study_commands"]

Sub = "argparse._SubParsersAction[argparse.ArgumentParser]"


class StudyCliError(Exception):
    """A user-facing error of the study commands (one line; exit code 2)."""


def _db_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--db", metavar="PATH", default=None,
                   help="experiment database (default: the user data dir, ocu-sim.sqlite3)")


def db_path(args: argparse.Namespace) -> Path:
    """The ``--db`` path (``~`` expanded) or the default database."""
    from ocu_server.experiment.store import default_db_path

    return Path(args.db).expanduser() if args.db else default_db_path()


def existing_db(args: argparse.Namespace) -> Path:
    """The database of a command that reads or adds to an existing study: refused when the file
    does not exist (no folder or empty database is created by a mistyped ``--db``)."""
    path = db_path(args)
    if not path.is_file():
        raise StudyCliError(f"no experiment database at {path} (create a study first: "
                            "'ocu-sim study create FILE.yaml' or 'ocu-sim batch'; or give --db)")
    return path


@contextmanager
def _store(args: argparse.Namespace, must_exist: bool = True) -> Iterator[Any]:
    from ocu_server.experiment.store import Store

    path = existing_db(args) if must_exist else db_path(args)
    try:
        store = Store(path)
    except StudyError as exc:
        raise StudyCliError(exc.message) from exc
    try:
        yield store
    except StudyError as exc:
        raise StudyCliError(exc.message) from exc
    finally:
        store.close()


def handle_user_errors(fn: Callable[[argparse.Namespace], int]
                       ) -> Callable[[argparse.Namespace], int]:
    """User errors (StudyError, invalid values) become one-line StudyCliError messages."""
    def run(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except StudyError as exc:
            raise StudyCliError(exc.message) from exc
        except ValueError as exc:
            raise StudyCliError(" ".join(str(exc).split())) from exc
        except OSError as exc:  # e.g. an --out that is a file, a folder without permission
            where = f"{exc.filename}: " if exc.filename else ""
            raise StudyCliError(f"{where}{exc.strerror or exc}") from exc
    return run


# -- commands -------------------------------------------------------------------------------
def _cmd_create(args: argparse.Namespace) -> int:
    from ocu_server.experiment.study import check_study_arenas, load_study

    definition = load_study(args.file)
    check_study_arenas(definition)
    with _store(args, must_exist=False) as store:
        rec = store.create_study(definition)
        print(f"created study {rec.name!r} (id {rec.id}) in {store.path}: "
              f"{len(definition.conditions)} conditions, design {definition.design}")
    return 0


def _cmd_register(args: argparse.Namespace) -> int:
    with _store(args) as store:
        p = store.register_participant(args.study, args.code)
        order = [t.condition for t in store.list_trials(args.study, p.code)]
        print(f"registered {p.code} (#{p.index}) in {args.study}: {' -> '.join(order)}")
    return 0


def _cmd_status(args: argparse.Namespace) -> int:
    with _store(args) as store:
        if args.study is None:
            studies = store.list_studies()
            if not studies:
                print(f"no studies in {store.path}")
            for s in studies:
                n = len(store.list_participants(s.name))
                print(f"{s.name}: {len(s.definition.conditions)} conditions "
                      f"({', '.join(c.name for c in s.definition.conditions)}), "
                      f"{n} participant(s), created {s.created_at}")
            return 0
        st = store.get_study(args.study)
        parts = store.list_participants(st.name)
        print(f"study {st.name}: design {st.definition.design}, {len(parts)} participant(s)")
        for p in parts:
            trials = store.list_trials(st.name, p.code)
            cells = []
            for t in trials:
                flag = "" if t.passed is None else (" pass" if t.passed else " FAIL")
                cells.append(f"{t.condition}[{t.status}{flag}]")
            nxt = store.next_trial(st.name, p.code)
            print(f"  {p.code} (#{p.index}): {' '.join(cells)}; next: "
                  f"{'-' if nxt is None else f'{nxt.condition} (trial {nxt.id})'}")
    return 0


def _cmd_recover(args: argparse.Namespace) -> int:
    """Mark a running trial incomplete by hand (one of another host known to be dead)."""
    with _store(args) as store:
        rec = store.recover_trial(args.trial_id)
        print(f"trial {rec.id} ({rec.participant} {rec.condition}) marked incomplete; its log "
              "is kept and the next run retries it")
    return 0


def _cmd_metrics(args: argparse.Namespace) -> int:
    from ocu_server.experiment.metrics import MetricsConfig, format_metrics_table, study_metrics

    if not args.window > 0:
        raise StudyCliError(f"--conflict-window must be > 0 s, got {args.window}")
    with _store(args) as store:
        rows = study_metrics(store, args.study, MetricsConfig(conflict_window_s=args.window))
        if args.json:
            print(json.dumps(rows, sort_keys=True, default=str))
        elif not rows:
            print(f"study {args.study}: no recorded trials yet")
        else:
            print(format_metrics_table(rows))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from ocu_server.experiment.export import export_study

    out = Path(args.out).expanduser()
    if out.exists() and not out.is_dir():
        raise StudyCliError(f"--out {out}: exists and is not a folder (export writes one file "
                            "per table into a folder)")
    with _store(args) as store:
        store.get_study(args.study)
        files = export_study(store, args.study, out, args.format)
        if args.mcap:
            from ocu_server.experiment.mcap_export import export_trial_mcap

            only = set(args.trial or ())
            for t in store.list_trials(args.study):
                if t.status != "planned" and (not only or t.id in only):
                    name = f"{args.study}_{t.participant}_{t.order_index:02d}_{t.condition}"
                    files.append(export_trial_mcap(store, t.id, out / "mcap"
                                                   / f"{name}_a{t.attempt}.mcap",
                                                   scans=not args.no_scans))
    for f in files:
        print(f)
    return 0


def _cmd_run(args: argparse.Namespace) -> int:
    """Run a study headless with simulated participants (for pilots and demos)."""
    import numpy as np

    from ocu_server.experiment.session import run_headless
    from ocu_server.experiment.simulated import TaskAnsweringOperator, save_simulated_tlx
    from ocu_server.trial.runner import OPERATOR_KINDS, make_operator

    if args.operator not in OPERATOR_KINDS:
        raise StudyCliError(f"unknown operator {args.operator!r}; choose one of "
                            f"{', '.join(OPERATOR_KINDS)}")
    if args.participants < 1:
        raise StudyCliError(f"--participants must be >= 1, got {args.participants}")
    with _store(args) as store:
        st = store.get_study(args.study)
        have = {p.code for p in store.list_participants(st.name)}
        for i in range(args.participants):
            code = f"{args.prefix}{i + 1:02d}"
            if code not in have:
                store.register_participant(st.name, code)
            rng = np.random.default_rng([st.definition.seed, i])
            while (tr := store.next_trial(st.name, code)) is not None:
                def factory(arena: Any, rec: Any, i: int = i, rng: Any = rng) -> Any:
                    kind = "idle" if rec.kind == "baseline" else args.operator
                    return TaskAnsweringOperator(make_operator(kind, arena, i), arena, rng)
                done = run_headless(store, tr.id, factory)
                save_simulated_tlx(store, done.id)
                print(f"{code} {done.condition}: {done.status} {done.end_reason} "
                      f"t={done.sim_time_s:.1f} s", file=sys.stderr, flush=True)
    return 0


def add_study_commands(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``study``, ``metrics`` and ``export`` to the ``ocu-sim`` subcommands."""
    s = sub.add_parser("study", help="experiment studies: create, register, status, run")
    ss = s.add_subparsers(dest="study_cmd", required=True,
                          metavar="{create,register,status,run,recover}")
    c = ss.add_parser("create", help="create a study from a YAML definition")
    c.add_argument("file", metavar="FILE.yaml")
    _db_arg(c)
    c.set_defaults(func=handle_user_errors(_cmd_create))
    r = ss.add_parser("register", help="register a participant (pseudonymous code)")
    r.add_argument("study")
    r.add_argument("code", help="pseudonymous code [A-Za-z0-9_-]{1,32}, never a name")
    _db_arg(r)
    r.set_defaults(func=handle_user_errors(_cmd_register))
    st = ss.add_parser("status", help="list studies, or one study's participants and trials")
    st.add_argument("study", nargs="?", default=None)
    _db_arg(st)
    st.set_defaults(func=handle_user_errors(_cmd_status))
    rn = ss.add_parser("run", help="run a study headless with simulated participants")
    rn.add_argument("study")
    rn.add_argument("--participants", type=int, default=1, metavar="N",
                    help="simulated participants (default 1)")
    rn.add_argument("--prefix", default="SIM", help="participant code prefix (default SIM)")
    rn.add_argument("--operator", default="delegating",
                    help="simulated operator model (default delegating)")
    _db_arg(rn)
    rn.set_defaults(func=handle_user_errors(_cmd_run))
    rc = ss.add_parser("recover", help="mark a running trial incomplete (e.g. one of another "
                                       "host whose process is gone); it is never done "
                                       "automatically for other hosts")
    rc.add_argument("trial_id", type=int, metavar="TRIAL_ID")
    _db_arg(rc)
    rc.set_defaults(func=handle_user_errors(_cmd_recover))
    m = sub.add_parser("metrics", help="per-trial metrics of a study as a table")
    m.add_argument("study")
    m.add_argument("--json", action="store_true", help="one JSON list instead of a table")
    m.add_argument("--conflict-window", dest="window", type=float, default=5.0, metavar="S",
                   help="revert window of a conflict for control (s, default 5)")
    _db_arg(m)
    m.set_defaults(func=handle_user_errors(_cmd_metrics))
    e = sub.add_parser("export", help="export a study (one file per table)")
    e.add_argument("study")
    e.add_argument("--format", choices=["csv", "parquet"], default="csv")
    e.add_argument("--out", required=True, metavar="DIR")
    e.add_argument("--mcap", action="store_true",
                   help="also one MCAP file per trial (Foxglove; needs the mcap package)")
    e.add_argument("--trial", type=int, action="append", metavar="ID",
                   help="with --mcap: only this trial (repeatable; default: every trial run)")
    e.add_argument("--no-scans", action="store_true",
                   help="with --mcap: leave the recorded laser scans out (smaller files)")
    _db_arg(e)
    e.set_defaults(func=handle_user_errors(_cmd_export))
