"""Scripted operators on the shipped arenas recover from a bump and always follow the route
(issue 16: usar_office's unmapped box stopped ``scripted``/``delegating`` for good after one
collision, and a goal click lost in the weak-WiFi office left the robot idling in autonomy)."""

from __future__ import annotations

import dataclasses

import pytest

from ocu_server.arena import load_arena
from ocu_server.operators.scripted import ScriptedDriver
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.runner import make_operator, run_trial
from ocu_server.trial.types import Event, OperatorInput, TrialState


@pytest.mark.parametrize(("mode", "operator", "localisation"), [
    ("teleop", "scripted", "truth"), ("hi", "delegating", "truth"),
    ("mi", "scripted", "amcl"), ("ri", "delegating", "truth")])
def test_usar_office_route_completes_after_the_bump(mode: str, operator: str,
                                                    localisation: str) -> None:
    arena = load_arena("usar_office")
    switcher = "fuzzy" if mode in ("mi", "ri") else "none"
    op = make_operator(operator, arena, 1)
    res = run_trial(arena, TrialConfig(mode=mode, switcher=switcher, localisation=localisation),
                    op, 1, max_time_s=400)
    s = res.summary
    assert s["completed"], (mode, operator, s["sim_time_s"], s["collisions"])
    assert s["collisions"] <= 3
    driver = op if isinstance(op, ScriptedDriver) else op.driver  # type: ignore[attr-defined]
    if mode == "teleop":
        assert driver.bumps >= 1  # it did bump into the unmapped box, and got away


class _LosesFirstClicks:
    """Drops the first click of every goal (as weak comms may): the operator must notice that
    the goal is not shown and click again."""

    def __init__(self, inner: ScriptedDriver) -> None:
        self.inner, self.name = inner, inner.name
        self.seen: list[tuple[float, float]] = []

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        inp = self.inner.act(state, events)
        if inp.goal is not None and (inp.goal.x, inp.goal.y) not in self.seen:
            self.seen.append((inp.goal.x, inp.goal.y))
            return dataclasses.replace(inp, goal=None)
        return inp


def test_scripted_operator_clicks_a_lost_goal_again() -> None:
    arena = load_arena("training")
    op = _LosesFirstClicks(make_operator("scripted", arena, 2))  # type: ignore[arg-type]
    res = run_trial(arena, TrialConfig(mode="autonomy", switcher="none", localisation="truth"),
                    op, 2, max_time_s=120)
    assert op.seen, "no goal was clicked"
    assert res.summary["completed"], res.summary["sim_time_s"]
