"""The ``ocu-sim`` command line: ``serve``, ``run``, ``arenas``, ``arena check``.

Every user error (bad arena, bad option value, unreachable goal...) ends with one line on stderr
``ocu-sim: error: ...`` and exit code 2 — never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

EXIT_USAGE = 2


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def _fail(msg: str) -> NoReturn:
    raise CliError(msg)


# -- run --------------------------------------------------------------------------------------
def _add_run(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from ocu_server.trial.runner import OPERATOR_KINDS

    p = sub.add_parser("run", help="run one trial headless, as fast as the CPU allows",
                       description="Run one trial headless with a simulated operator and print "
                                   "its summary.")
    p.add_argument("--arena", default="sim_maze",
                   help="arena name or path (folder or scenario.yaml)")
    p.add_argument("--mode", default="autonomy", choices=["teleop", "autonomy", "hi", "mi", "ri"],
                   help="control mode (default: autonomy)")
    p.add_argument("--operator", default="waypoints", choices=OPERATOR_KINDS,
                   help="simulated operator (default: waypoints)")
    p.add_argument("--switcher", default="fuzzy", choices=["fuzzy", "threshold", "none"],
                   help="LOA switcher used in mi/ri (default: fuzzy EMICS)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--max-time", type=float, default=900.0, metavar="S",
                   help="simulated time limit in seconds (default 900)")
    p.add_argument("--no-noise", action="store_true", help="disable the laser-noise regions")
    p.add_argument("--localisation", choices=["amcl", "truth"], default="amcl",
                   help="particle filter (default) or perfect localisation")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--events", action="store_true", help="include the event list")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=_cmd_run)


def _cmd_run(args: argparse.Namespace) -> int:
    from ocu_server.trial.config import TrialConfig
    from ocu_server.trial.runner import make_operator, run_trial
    from ocu_server.trial.trial import Trial

    if not args.max_time > 0:
        _fail(f"--max-time must be > 0 s, got {args.max_time}")
    arena = _load_arena(args.arena)
    try:
        config = TrialConfig(mode=args.mode, switcher=args.switcher,
                             laser_noise=not args.no_noise, localisation=args.localisation)
    except ValueError as exc:
        _fail(f"invalid trial configuration: {exc}")
    operator = make_operator(args.operator, arena, args.seed)

    def progress(trial: Trial) -> None:
        if not args.quiet:
            print(f"[ocu-sim] t={trial.t:7.1f} s  waypoint {trial.route_index}/{len(trial.route)}"
                  f"  loa={trial.loa.value}  collisions={trial.body.collisions}",
                  file=sys.stderr, flush=True)

    result = run_trial(arena, config, operator, args.seed, max_time_s=args.max_time,
                       progress=progress)
    out: dict[str, Any] = dict(result.summary)
    if args.events:
        out["events"] = [e.to_dict() for e in result.events]
    if args.json:
        print(json.dumps(out, sort_keys=True))
    else:
        _print_summary(out)
    return 0


def _print_summary(s: dict[str, Any]) -> None:
    print(f"arena {s['arena']}  mode {s['mode']}  operator {s['operator']}  seed {s['seed']}")
    print(f"  completed          {s['completed']}")
    print(f"  sim time           {s['sim_time_s']:.1f} s  (wall {s['wall_time_s']:.2f} s, "
          f"{s['real_time_factor']:.0f}x real time)")
    print(f"  collisions         {s['collisions']}")
    print(f"  path length        {s['path_length_m']:.2f} m")
    print(f"  leg times          {', '.join(f'{x:.1f}' for x in s['leg_times_s']) or '-'} s")
    le = s["localisation_error_m"]
    print(f"  localisation error mean {le['mean']:.3f} m, max {le['max']:.3f} m")
    sw = s["loa_switches"]
    print(f"  LOA switches       {sw['total']} (operator {sw['operator']}, emics {sw['emics']}, "
          f"system {sw['system']})")
    tl = s["time_in_loa_s"]
    print("  time in LOA        " + ", ".join(f"{k} {v:.1f} s" for k, v in tl.items()))
    for e in s.get("events", []):
        print(f"  {e['t']:8.2f}  {e['type']}  "
              + json.dumps({k: v for k, v in e.items() if k not in ('t', 'type')}))


# -- arenas -----------------------------------------------------------------------------------
def _load_arena(name_or_path: str) -> Any:
    from ocu_server.arena import ArenaError, load_arena

    try:
        return load_arena(name_or_path)
    except ArenaError as exc:
        _fail(str(exc))


def _add_arenas(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("arenas", help="list the available arenas")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_arenas)
    a = sub.add_parser("arena", help="arena tools")
    asub = a.add_subparsers(dest="arena_cmd", required=True, metavar="{check}")
    c = asub.add_parser("check", help="validate an arena (name or path) and summarise it")
    c.add_argument("path", help="arena name, arena folder or scenario.yaml")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_cmd_arena_check)


def _cmd_arenas(args: argparse.Namespace) -> int:
    from ocu_server.arena import list_arenas

    infos = list_arenas()
    if args.json:
        print(json.dumps([{"name": i.name, "path": str(i.path), "description": i.description}
                          for i in infos]))
    else:
        for i in infos:
            print(f"{i.name:14s} {i.description}  ({i.path})")
    return 0


def _cmd_arena_check(args: argparse.Namespace) -> int:
    from ocu_server.arena import ArenaError, check_arena

    try:
        report = check_arena(args.path)
    except ArenaError as exc:
        _fail(str(exc))
    print(report.format())
    return 0


# -- serve ------------------------------------------------------------------------------------
def _add_serve(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    try:
        from ocu_server.api.serve import add_serve_arguments, serve_from_args
    except ImportError:
        return
    p = sub.add_parser("serve", help="start the OCU web server")
    add_serve_arguments(p)
    p.set_defaults(func=serve_from_args)


# -- main -------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"ocu-sim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    from ocu_server import __version__

    parser = _Parser(prog="ocu-sim", description="Operator Control Unit simulator for "
                                                 "variable-autonomy research.")
    parser.add_argument("--version", action="version", version=f"ocu-sim {__version__}")
    sub: argparse._SubParsersAction[argparse.ArgumentParser] = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser)
    _add_serve(sub)
    _add_run(sub)
    _add_arenas(sub)
    from ocu_server.experiment.cli import add_study_commands

    add_study_commands(sub)
    from ocu_server.experiment.analysis_cli import add_analysis_commands

    add_analysis_commands(sub)
    from ocu_server.experiment.replicate_cli import add_replicate_command

    add_replicate_command(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from ocu_server.experiment.cli import StudyCliError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except (CliError, StudyCliError) as exc:
        print(f"ocu-sim: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
