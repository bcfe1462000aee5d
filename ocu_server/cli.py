"""The ``ocu-sim`` command line: ``serve``, ``run``, ``arenas``, ``arena check``.

Every user error (bad arena, bad option value, unreachable goal...) ends with one line on stderr
``ocu-sim: error: ...`` and exit code 2 — never a traceback.

Start-up is cheap: each subcommand imports what it needs when it runs (``ocu-sim --version``
and ``ocu-sim arenas`` load neither numpy nor the server stack; ``benchmarks/bench_cli.py``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

EXIT_USAGE = 2
# ``ocu_server.trial.runner.OPERATOR_KINDS``, repeated here so that building the parser does not
# import the simulation (a test checks the two agree).
OPERATOR_KINDS = ("waypoints", "scripted", "idle", "delegating", "human")
# ``ocu_server.switching.switchers.SWITCHER_NAMES``, repeated for the same reason (tested).
SWITCHER_KINDS = ("fuzzy", "threshold", "ca", "hier", "nemics", "none")


class CliError(Exception):
    """A user-facing error: printed as one line, exit code 2."""


def _fail(msg: str) -> NoReturn:
    raise CliError(msg)


# -- run --------------------------------------------------------------------------------------
def seed_arg(text: str) -> int:
    """argparse type of a random seed: an integer in [0, 2**63)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seed {text!r}: expected an integer "
                                         ">= 0") from None
    if not 0 <= value < 2**63:
        raise argparse.ArgumentTypeError(f"invalid seed {value}: must be >= 0 and < 2**63")
    return value


def _add_run(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("run", help="run one trial headless, as fast as the CPU allows",
                       description="Run one trial headless with a simulated operator and print "
                                   "its summary.")
    p.add_argument("--arena", default="sim_maze",
                   help="arena name or path (folder or scenario.yaml)")
    p.add_argument("--mode", default="autonomy", choices=["teleop", "autonomy", "hi", "mi", "ri"],
                   help="control mode (default: autonomy)")
    p.add_argument("--operator", default="waypoints", choices=OPERATOR_KINDS,
                   help="simulated operator (default: waypoints)")
    p.add_argument("--switcher", default="fuzzy", choices=list(SWITCHER_KINDS),
                   help="LOA switcher used in mi/ri (default: fuzzy EMICS; ca, hier, nemics: "
                        "the lab's successors, see docs/switchers.md; none: no switcher)")
    p.add_argument("--seed", type=seed_arg, default=0, help="random seed (>= 0, default 0)")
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

    if not (args.max_time > 0 and math.isfinite(args.max_time)):
        _fail(f"--max-time must be a finite number > 0 s, got {args.max_time}")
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

    watch = _ExpertRotationWatch(operator)
    result = run_trial(arena, config, watch, args.seed, max_time_s=args.max_time,
                       progress=progress)
    out: dict[str, Any] = dict(result.summary)
    out["expert_rotating_in_place_s"] = round(watch.rotating_s, 3)
    if args.events:
        out["events"] = [e.to_dict() for e in result.events]
    if args.json:
        print(json.dumps(out, sort_keys=True))
    else:
        _print_summary(out)
    return 0


class _ExpertRotationWatch:
    """Wraps an operator; adds up the simulated time (s) in which the expert planner turned on
    the spot (0 m/s asked) while the robot stood: EMICS's error is 0 then, so it cannot take
    over a standing robot there (faithful to the original; see README)."""

    def __init__(self, operator: Any) -> None:
        self.operator = operator
        self.name = operator.name
        self.rotating_s = 0.0
        self._t: float | None = None

    def act(self, state: Any, events: Any) -> Any:
        ex = state.expert_cmd
        if (self._t is not None and ex is not None and abs(ex.v) < 0.005 and abs(ex.w) > 0.01
                and abs(state.velocity.v) < 0.005):
            self.rotating_s += state.t - self._t
        self._t = state.t
        return self.operator.act(state, events)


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
    rot = s.get("expert_rotating_in_place_s", 0.0)
    if rot > 0 and s["mode"] in ("mi", "ri"):
        print(f"  EMICS              expert rotating in place: error 0 for {rot:.1f} s "
              "while the robot stood (EMICS cannot hand over then)")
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
def _add_serve(sub: argparse._SubParsersAction[argparse.ArgumentParser], full: bool) -> None:
    """``serve``; its options (and the server stack) only when ``full`` (the command is serve)."""
    p = sub.add_parser("serve", help="start the OCU web server",
                       description="Start the OCU web server (FastAPI on uvicorn).")
    if full:
        from ocu_server.api.serve import add_serve_arguments

        add_serve_arguments(p)
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    from ocu_server.api.serve import serve_from_args

    _load_arena(args.arena)  # one line and exit 2, before anything starts
    _check_port_free(args.host, args.port)
    return serve_from_args(args)


def _check_port_free(host: str, port: int) -> None:
    """Fail with one line when ``host:port`` cannot be listened on (in use, no permission), so
    that no "serving at" banner is printed for a server that never starts."""
    import errno
    import socket

    if not 0 <= port <= 65535:
        _fail(f"--port must be in 0..65535, got {port}")
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM,
                                   flags=socket.AI_PASSIVE)
    except socket.gaierror as exc:
        _fail(f"--host {host!r}: {exc.strerror}")
    family, kind, proto, _, addr = infos[0]
    with socket.socket(family, kind, proto) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn does
        try:
            sock.bind(addr)
        except OSError as exc:
            why = ("address already in use (another server? choose --port)"
                   if exc.errno == errno.EADDRINUSE else exc.strerror or str(exc))
            _fail(f"cannot listen on {host}:{port}: {why}")


# -- main -------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"ocu-sim: error: {message}\n")


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (first word not starting with ``-``), if any."""
    return next((a for a in argv if not a.startswith("-")), None)


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The ``ocu-sim`` parser. ``argv`` (default ``sys.argv[1:]``) tells which subcommand will
    run, so that only its heavy option tables are built (``serve``'s need the server stack)."""
    from ocu_server import __version__

    command = _command_of(sys.argv[1:] if argv is None else argv)

    parser = _Parser(prog="ocu-sim", description="Operator Control Unit simulator for "
                                                 "variable-autonomy research.")
    parser.add_argument("--version", action="version", version=f"ocu-sim {__version__}")
    sub: argparse._SubParsersAction[argparse.ArgumentParser] = parser.add_subparsers(
        dest="command", required=True, parser_class=_Parser)
    _add_serve(sub, full=command == "serve")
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

    parser = build_parser(argv)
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
