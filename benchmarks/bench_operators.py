"""Per-call cost of the simulated human operator: median wall time of ``HumanOperator.act`` while
it drives the training course (teleop) and of ``PopulationModel.sample``."""

from __future__ import annotations

import statistics
import time

import numpy as np

from ocu_server.arena import load_arena
from ocu_server.operators.human import HumanOperator
from ocu_server.operators.params import OperatorParams
from ocu_server.operators.population import PopulationModel
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import Event


def main() -> None:
    arena = load_arena("training")
    trial = Trial(arena, TrialConfig(mode="teleop", localisation="truth", max_time_s=60.0), 1)
    op = HumanOperator(arena, OperatorParams(), np.random.default_rng(1))
    costs: list[float] = []
    events: list[Event] = []
    while not trial.ended:
        state = trial.snapshot()
        t0 = time.perf_counter()
        inp = op.act(state, events)
        costs.append(time.perf_counter() - t0)
        events = trial.step(inp)
    print(f"HumanOperator.act: median {statistics.median(costs) * 1e6:.0f} us, "
          f"p95 {np.percentile(costs, 95) * 1e6:.0f} us over {len(costs)} ticks")
    pop = PopulationModel()
    t0 = time.perf_counter()
    for i in range(200):
        pop.sample(i)
    print(f"PopulationModel.sample: mean {(time.perf_counter() - t0) / 200 * 1e6:.0f} us")


if __name__ == "__main__":
    main()
