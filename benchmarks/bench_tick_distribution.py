"""Distribution of one trial's per-tick work: what a live session's neighbours on the same
worker wait behind.

Runs the whole sim_maze autonomy route (waypoint operator, AMCL, seed 0 unless ``--seed``)
headless and times each ``Trial.step`` (wall ``perf_counter``, s -> ms), then prints p50 / p90 /
p99 / p99.9 / max, the same by what the robot's navigator did on the tick (an obstacle re-plan,
a 1 Hz re-extraction that changed the path, other navigation ticks, ticks without
navigation), the ticks over ``--over`` ms with their events, and the garbage collections seen
(generation, longest pause). Usage:
``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_tick_distribution.py [--over 8]
[--clock wall|cpu] [--list N]``.
"""

from __future__ import annotations

import argparse
import collections
import gc
import time
from typing import Any

import numpy as np

from ocu_server.arena import load_arena
from ocu_server.nav import kernels
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--over", type=float, default=8.0, help="list ticks over this (ms)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="time each step by the wall clock (what a neighbour waits) or by "
                    "this thread's CPU time (robust on a loaded machine)")
    ap.add_argument("--list", type=int, default=30, help="list at most this many heavy ticks")
    a = ap.parse_args()
    clock = time.perf_counter if a.clock == "wall" else time.thread_time
    kernels.warm_up()
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy"), seed=a.seed)
    operator = make_operator("waypoints", arena, a.seed)
    pauses: list[tuple[int, float]] = []
    started = [0.0]

    def on_gc(phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            started[0] = time.perf_counter()
        else:
            pauses.append((int(info["generation"]), time.perf_counter() - started[0]))

    gc.callbacks.append(on_gc)
    events: list[Event] = []
    work: list[float] = []
    heavy: list[tuple[int, float, list[str]]] = []
    kinds: dict[str, list[float]] = collections.defaultdict(list)
    nav = trial.autonomy
    while not trial.ended:
        inp = operator.act(trial.snapshot(), events)
        blocked_t, plan_t, version = nav._blocked_t, nav._last_plan_t, nav.path_version
        t0 = clock()
        events = trial.step(inp)
        ms = (clock() - t0) * 1e3
        work.append(ms)
        # what the robot's navigator did on this tick (private fields, read only)
        if nav._blocked_t != blocked_t:
            kinds["obstacle re-plan (static map + local window)"].append(ms)
        elif nav._last_plan_t != plan_t and nav.path_version != version:
            kinds["re-extraction (1 Hz), new path"].append(ms)
        elif trial.tick % 2 == 1:  # the tick before the step's advance: a nav tick
            kinds["other navigation ticks"].append(ms)
        else:
            kinds["ticks without navigation"].append(ms)
        if ms > a.over:
            heavy.append((trial.tick, round(ms, 1), [e.type for e in events][:4]))
    gc.callbacks.remove(on_gc)
    w = np.asarray(work)
    p50, p90, p99, p999 = np.percentile(w, [50, 90, 99, 99.9])
    print(f"{len(w)} ticks ({trial.t:.1f} s simulated, {a.clock} clock): work p50 {p50:.2f}  "
          f"p90 {p90:.2f}  p99 {p99:.2f}  p99.9 {p999:.2f}  max {w.max():.1f} ms "
          f"(first tick {w[0]:.1f}, max after it {w[1:].max():.1f}); total {w.sum() / 1e3:.2f} s")
    for kind, ms_list in kinds.items():
        k = np.asarray(ms_list)
        print(f"  {kind}: {k.size} ticks, median {np.median(k):.2f} ms, p90 "
              f"{np.percentile(k, 90):.2f}, max {k.max():.1f}")
    print(f"ticks over {a.over:g} ms: {len(heavy)}")
    for tick, ms, types in heavy[:a.list]:
        print(f"  tick {tick:6d}  {ms:6.1f} ms  {', '.join(types)}")
    gens = collections.Counter(g for g, _ in pauses)
    longest = max((d for _, d in pauses), default=0.0) * 1e3
    print(f"garbage collections by generation {dict(gens)}; longest pause {longest:.2f} ms")


if __name__ == "__main__":
    main()
