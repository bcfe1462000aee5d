"""Replay of the DWA planning calls of a real sim_maze route: per-call cost of
:func:`ocu_server.nav.kernels.dwa_plan` alone, and a bit-for-bit check of its results.

Run: ``.venv/bin/python benchmarks/bench_dwa_replay.py --record /tmp/dwa_calls.pkl`` (records
every ``--every``-th call of the first ``--seconds`` simulated seconds of the autonomy route,
seed 0, both the expert's static-map planner and the robot's local-costmap planner, with the
kernel's results), then ``... --replay /tmp/dwa_calls.pkl [--repeat R]``: replays them with the
kernel of this checkout, prints the median and total CPU time per call and how many results
differ from the recorded ones (0 = the same values). A recording made with one checkout and
replayed with another compares the two kernels on exactly the same inputs.
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time
from typing import Any

import numpy as np

from ocu_server.arena import load_arena
from ocu_server.nav import kernels
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event


def _freeze(a: Any, static_ids: dict[int, Any]) -> Any:
    """A copy of a per-call array (the local window, the path); the big padded static-map
    arrays are kept by reference (they do not change during a trial)."""
    if isinstance(a, np.ndarray):
        if a.size > 100_000:
            static_ids.setdefault(id(a), a)
            return a
        return a.copy()
    return a


def record(out: str, seconds: float, every: int) -> None:
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy"), seed=0)
    operator = make_operator("waypoints", arena, 0)
    orig = kernels.dwa_plan
    calls: list[tuple[tuple[Any, ...], tuple[Any, ...]]] = []
    count = [0]
    static_ids: dict[int, Any] = {}

    def spy(*args: Any) -> Any:
        res = orig(*args)
        count[0] += 1
        if count[0] % every == 0:
            calls.append((tuple(_freeze(a, static_ids) for a in args), res))
        return res

    kernels.dwa_plan = spy  # type: ignore[assignment]
    try:
        events: list[Event] = []
        while not trial.ended and trial.t < seconds:
            events = trial.step(operator.act(trial.snapshot(), events))
    finally:
        kernels.dwa_plan = orig
    with open(out, "wb") as f:
        pickle.dump(calls, f, protocol=pickle.HIGHEST_PROTOCOL)
    print(f"recorded {len(calls)} of {count[0]} calls ({trial.t:.1f} s simulated) -> {out}")


def _same(a: tuple[Any, ...], b: tuple[Any, ...]) -> bool:
    return all((x == y) or (x != x and y != y) for x, y in zip(a, b, strict=True))


def replay(path: str, repeat: int) -> None:
    with open(path, "rb") as f:
        calls: list[tuple[tuple[Any, ...], tuple[Any, ...]]] = pickle.load(f)
    kernels.warm_up()
    diff = 0
    for args, res in calls:
        if not _same(tuple(kernels.dwa_plan(*args)), tuple(res)):
            diff += 1
    per_call: list[list[float]] = [[] for _ in calls]
    totals = []
    for _ in range(repeat):
        t_all = time.process_time()
        for i, (args, _res) in enumerate(calls):
            t0 = time.perf_counter_ns()
            kernels.dwa_plan(*args)
            per_call[i].append((time.perf_counter_ns() - t0) / 1000.0)
        totals.append(time.process_time() - t_all)
    best = [min(p) for p in per_call]  # per call: the least disturbed of the repeats
    print(f"{len(calls)} calls, results differing from the recording: {diff}")
    print(f"per call (us, min over {repeat} repeats): median {statistics.median(best):.1f}, "
          f"mean {statistics.mean(best):.1f}; CPU s per pass: "
          f"{', '.join(f'{t:.3f}' for t in totals)} (median {statistics.median(totals):.3f})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--record", metavar="FILE")
    ap.add_argument("--replay", metavar="FILE")
    ap.add_argument("--seconds", type=float, default=400.0)
    ap.add_argument("--every", type=int, default=4)
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    if a.record:
        record(a.record, a.seconds, a.every)
    if a.replay:
        replay(a.replay, a.repeat)


if __name__ == "__main__":
    main()
