"""CPU time of whole trials outside the DWA and the local costmap (issue 13, items 2 and 5).

Run: ``PYTHONPATH=$PWD .venv/bin/python benchmarks/bench_rest.py [--cases autonomy human]``.
Runs the sim_maze route (autonomy, waypoint operator; and the human-operator MI trial with the
fuzzy switcher), seed 0, with ``DwaPlanner.compute`` and ``LocalCostmap.update`` wrapped in
thread-CPU timers, and prints the trial's CPU time, those two and the rest (the laser, the
particle filter, the global planner, the body, the operator model, the Trial's bookkeeping).
The wrappers cost ~1 us per call (~16 000 calls per route). Runs on any checkout that has
these two methods, so paired A/B runs against main are possible.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

from ocu_server.arena import load_arena
from ocu_server.nav import costmap, dwa, kernels
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event

_ACC: defaultdict[str, float] = defaultdict(float)


def _timed(cls: type, name: str) -> None:
    f: Callable[..., Any] = getattr(cls, name)
    tt = time.thread_time

    def wrapper(*a: Any, **k: Any) -> Any:
        t0 = tt()
        r = f(*a, **k)
        _ACC[name] += tt() - t0
        return r

    setattr(cls, name, wrapper)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", nargs="+", default=["autonomy", "human"],
                    choices=["autonomy", "human"])
    a = ap.parse_args()
    _timed(dwa.DwaPlanner, "compute")
    _timed(costmap.LocalCostmap, "update")
    kernels.warm_up()
    try:  # the global planner's, laser's and particle filter's kernels (if this code has them)
        from ocu_server.nav import planner_kernels
        planner_kernels.warm_up_global()
    except ImportError:
        pass
    arena = load_arena("sim_maze")
    for case in a.cases:
        _ACC.clear()
        if case == "autonomy":
            trial = Trial(arena, TrialConfig(mode="autonomy"), seed=0)
            op = make_operator("waypoints", arena, 0)
        else:
            trial = Trial(arena, TrialConfig(mode="mi", switcher="fuzzy"), seed=0)
            op = make_operator("human", arena, 0)
        events: list[Event] = []
        t0 = time.thread_time()
        while not trial.ended:
            events = trial.step(op.act(trial.snapshot(), events))
        total = time.thread_time() - t0
        d, c = _ACC["compute"], _ACC["update"]
        print(f"{case}: sim {trial.t:.1f} s, CPU {total:.2f} s = DWA {d:.2f} + local costmap "
              f"{c:.2f} + rest {total - d - c:.2f} s")


if __name__ == "__main__":
    main()
