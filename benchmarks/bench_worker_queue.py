"""Tick lateness of N live sessions on one worker's event loop, *simulated* from measured work:
what a worker would do on a core of its own (an estimate for an idle machine, measured on a
loaded one).

Part 1 (measured): N ``Session`` engines (sim_maze, mode ``autonomy`` along the route, a zero
teleop every tick, seeds 0..N-1), each tick run in turn headless (``Session._tick``: input,
``Trial.step``, snapshot, publishing; broadcasts pickled as a worker's ``frames`` message), CPU
time per tick (``time.process_time``, so other processes' load matters little).

Part 2 (model): one core runs the ticks in deadline order (session i's tick k is due at
``k * dt + phase_for(2 i + 1)``, the phases a worker's sessions get when 2N are placed on 2
workers); a tick starts when it is due or when the previous one ends, and takes its measured CPU.
Lateness = start - due. Not modelled: the pipe to the front, the front and the client sharing
the cores, OS preemption, timer granularity (~1 ms) - the real figure is this plus those.

Usage: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_worker_queue.py [--sessions 10]
[--ticks 800]``; with another checkout on ``PYTHONPATH`` it measures that one.
"""

from __future__ import annotations

import argparse
import asyncio
import pickle
import time

import numpy as np
import numpy.typing as npt

from ocu_server.api.protocol import GoalCommand, TeleopCommand
from ocu_server.api.session import ClientConn, Session, phase_for
from ocu_server.api.settings import ServerSettings
from ocu_server.arena import load_arena
from ocu_server.nav import kernels
from ocu_server.tasks.prompts import attach_task_content
from ocu_server.trial import Trial, TrialConfig

WARMUP_TICKS = 20  # the first plans and compilations: not measured


class _Engine(Session):
    """A session whose broadcasts are pickled (as a worker's ``frames`` message) and dropped."""

    def _broadcast(self, frames: list[tuple[str, bool]]) -> None:
        pickle.dumps([("frames", self.id, frames, None)], protocol=pickle.HIGHEST_PROTOCOL)


async def measure(n: int, ticks: int) -> npt.NDArray[np.float64]:
    """CPU seconds of each session's ticks, (n, ticks)."""
    kernels.warm_up()
    arena = load_arena("sim_maze")
    route = arena.route_poses()
    sessions: list[tuple[_Engine, ClientConn]] = []
    seq = [0] * n
    nxt = [1] * n

    def goal(i: int) -> None:
        s, c = sessions[i]
        g = route[nxt[i] % len(route)]
        nxt[i] += 1
        seq[i] += 1
        s.submit(c, GoalCommand(type="goal", seq=seq[i], x=g.x, y=g.y, theta=g.theta))

    for i in range(n):
        trial = Trial(arena, TrialConfig(mode="autonomy"), seed=i)
        attach_task_content(trial)
        s = _Engine(f"s{i}", arena, trial, ServerSettings(), arena_name="sim_maze",
                    mode="autonomy", switcher="fuzzy", seed=i, phase_s=0.0)
        c = ClientConn("c", 64)
        s.attach(client=c)
        sessions.append((s, c))
        goal(i)
    work = np.zeros((n, ticks))
    for k in range(ticks + WARMUP_TICKS):
        for i, (s, c) in enumerate(sessions):
            seq[i] += 1
            s.submit(c, TeleopCommand(type="teleop", seq=seq[i], v=0.0, w=0.0))
            t0 = time.process_time()
            await s._tick()
            dt = time.process_time() - t0
            c._outbox.clear()
            if k >= WARMUP_TICKS:
                work[i, k - WARMUP_TICKS] = dt
            if s.latest is not None and s.latest.goal_status in ("succeeded", "aborted"):
                goal(i)
    return work


def simulate(work: npt.NDArray[np.float64], period_s: float) -> npt.NDArray[np.float64]:
    """Lateness (s) of every tick when one core runs them in deadline order."""
    n, ticks = work.shape
    due = sorted((k * period_s + phase_for(2 * i + 1, period_s), i, k)
                 for i in range(n) for k in range(ticks))
    free = 0.0
    late = np.empty(len(due))
    for j, (d, i, k) in enumerate(due):
        start = max(d, free)
        late[j] = start - d
        free = start + work[i, k]
    return late


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=10, help="sessions on the worker")
    ap.add_argument("--ticks", type=int, default=800, help="measured ticks per session")
    args = ap.parse_args()
    period = 1.0 / ServerSettings().sim_rate_hz
    work = asyncio.run(measure(args.sessions, args.ticks))
    w = work.ravel() * 1e3
    late = simulate(work, period) * 1e3
    print(f"{args.sessions} sim_maze autonomy sessions on one worker, {args.ticks} ticks each "
          f"at {1.0 / period:g} Hz")
    print(f"tick CPU (ms)            mean {w.mean():.3f}  p50 {np.median(w):.3f}  "
          f"p99 {np.percentile(w, 99):.2f}  max {w.max():.1f}  "
          f"(the worker {100.0 * work.sum() / (args.ticks * period):.0f} % busy)")
    print(f"simulated lateness (ms)  p50 {np.percentile(late, 50):.2f}  "
          f"p99 {np.percentile(late, 99):.2f}  max {late.max():.1f}  (one core, nothing else "
          f"on it)")


if __name__ == "__main__":
    main()
