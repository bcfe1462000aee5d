"""Headless runs: step a Trial as fast as the CPU allows with a simulated operator."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ocu_server.arena import Arena
from ocu_server.operators.base import Operator
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import Event, OperatorInput

OPERATOR_KINDS = ("waypoints", "scripted", "idle", "delegating", "human")
DEFAULT_MAX_TIME_S = 900.0


def make_operator(kind: str, arena: Arena, seed: int) -> Operator:
    """Build a named simulated operator with its own random stream derived from ``seed``."""
    from ocu_server.operators.scripted import DelegatingOperator, ScriptedDriver
    from ocu_server.operators.waypoints import IdleOperator, WaypointsOperator

    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x0CE]))
    if kind == "waypoints":
        return WaypointsOperator(arena)
    if kind == "idle":
        return IdleOperator(arena)
    if kind == "scripted":
        return ScriptedDriver(arena, rng)
    if kind == "delegating":
        return DelegatingOperator(arena, rng)
    if kind == "human":
        from ocu_server.operators.human import HumanOperator
        from ocu_server.operators.params import OperatorParams

        return HumanOperator(arena, OperatorParams(), rng)
    raise ValueError(f"unknown operator {kind!r}; choose one of {', '.join(OPERATOR_KINDS)}")


@dataclass
class RunResult:
    """The outcome of one headless run."""

    summary: dict[str, Any]
    events: list[Event] = field(default_factory=list)
    inputs: list[OperatorInput] = field(default_factory=list)


def run_trial(arena: Arena, config: TrialConfig, operator: Operator, seed: int,
              max_time_s: float | None = DEFAULT_MAX_TIME_S, record_inputs: bool = False,
              progress: Callable[[Trial], None] | None = None,
              progress_every_s: float = 30.0) -> RunResult:
    """Run until the route is completed or ``max_time_s`` of simulated time has passed."""
    if max_time_s is not None:
        config = config.model_copy(update={"max_time_s": max_time_s})
    trial = Trial(arena, config, seed=seed)
    from ocu_server.operators.negotiation import with_negotiation

    operator = with_negotiation(operator, config.switcher, seed)
    wall0 = time.perf_counter()
    events: list[Event] = []
    inputs: list[OperatorInput] = []
    next_progress = progress_every_s
    while not trial.ended:
        inp = operator.act(trial.snapshot(), events)
        if record_inputs:
            inputs.append(inp)
        events = trial.step(inp)
        if progress is not None and trial.t >= next_progress:
            progress(trial)
            next_progress += progress_every_s
    summary = trial.summary()
    summary["operator"] = operator.name
    summary["wall_time_s"] = round(time.perf_counter() - wall0, 3)
    summary["real_time_factor"] = round(trial.t / max(summary["wall_time_s"], 1e-9), 1)
    return RunResult(summary=summary, events=list(trial.events), inputs=inputs)
