"""What a live session's tick costs besides ``Trial.step``: publishing (encoding the state,
scan and path frames) and the snapshot, headless, in CPU time (so the machine's load matters
little).

Runs one ``Session`` (the engine a worker runs) on sim_maze in mode ``autonomy`` along the route
(a goal per waypoint, the next when one ends, a zero teleop every tick like the load test's
driver), without sockets: its broadcasts are pickled as a worker would send them to the front,
then dropped. Prints per-tick CPU (``time.process_time``, ms) of ``Trial.step``, ``snapshot``,
``_publish`` and the pickle, and of the encoders inside ``_publish`` per call.

Usage: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_publish.py [--ticks 1200]``; with
another checkout on ``PYTHONPATH`` it measures that one (paired A/B runs).
"""

from __future__ import annotations

import argparse
import asyncio
import pickle
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import ocu_server.api.session as session_mod
from ocu_server.api.protocol import GoalCommand, TeleopCommand
from ocu_server.api.session import ClientConn, Session
from ocu_server.api.settings import ServerSettings
from ocu_server.arena import load_arena
from ocu_server.nav import kernels
from ocu_server.tasks.prompts import attach_task_content
from ocu_server.trial import Trial, TrialConfig

ENCODERS = ("scan_msg", "path_msg", "state_frame", "state_message", "switcher_json")
WARMUP_TICKS = 50


class _Engine(Session):
    """A session whose broadcasts are pickled (as a worker's ``frames`` message) and dropped."""

    out: list[bytes]

    def _broadcast(self, frames: list[tuple[str, bool]]) -> None:
        self.out.append(pickle.dumps([("frames", self.id, frames, None)],
                                     protocol=pickle.HIGHEST_PROTOCOL))


def _timed(fn: Callable[..., Any], into: list[float]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        t0 = time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            into.append(time.process_time() - t0)
    return wrapper


async def run(ticks: int) -> dict[str, list[float]]:
    kernels.warm_up()
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy"), seed=0)
    attach_task_content(trial)
    s = _Engine("bench", arena, trial, ServerSettings(), arena_name="sim_maze", mode="autonomy",
                switcher="fuzzy", seed=0, phase_s=0.0)
    s.out = []
    client = ClientConn("c", 64)
    s.attach(client=client)
    times: dict[str, list[float]] = {k: [] for k in ("step", "snapshot", "publish", "pickle")}
    for name in ENCODERS:  # the encoders _publish calls (whichever this checkout has)
        if hasattr(session_mod, name):
            times[name] = []
            setattr(session_mod, name, _timed(getattr(session_mod, name), times[name]))
    trial.step = _timed(trial.step, times["step"])  # type: ignore[method-assign]
    trial.snapshot = _timed(trial.snapshot, times["snapshot"])  # type: ignore[method-assign]
    s._publish = _timed(s._publish, times["publish"])  # type: ignore[method-assign]
    route = arena.route_poses()
    seq, nxt = 0, 1

    def goal() -> None:
        nonlocal seq, nxt
        g = route[nxt % len(route)]
        seq += 1
        s.submit(client, GoalCommand(type="goal", seq=seq, x=g.x, y=g.y, theta=g.theta))
        nxt += 1

    goal()
    for k in range(ticks + WARMUP_TICKS):
        if k == WARMUP_TICKS:  # the first ticks plan and compile: not measured
            for v in times.values():
                v.clear()
        seq += 1
        s.submit(client, TeleopCommand(type="teleop", seq=seq, v=0.0, w=0.0))
        await s._tick()
        t0 = time.process_time()
        s.out.clear()
        client._outbox.clear()
        times["pickle"].append(time.process_time() - t0)
        if s.latest is not None and s.latest.goal_status in ("succeeded", "aborted"):
            goal()
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=1200)
    args = ap.parse_args()
    times = asyncio.run(run(args.ticks))
    n = len(times["step"])
    print(f"sim_maze autonomy, one session, {n} ticks measured (CPU time, ms)")
    print(f"{'part':14s} {'calls':>6s} {'per tick':>9s} {'mean':>8s} {'p50':>8s} {'p99':>8s} "
          f"{'max':>8s}")
    for k, v in times.items():
        if not v:
            continue
        a = np.asarray(v) * 1e3
        print(f"{k:14s} {a.size:6d} {a.sum() / n:9.3f} {a.mean():8.3f} {np.median(a):8.3f} "
              f"{np.percentile(a, 99):8.3f} {a.max():8.3f}")


if __name__ == "__main__":
    main()
