"""TaskManager region rules (on_leg_from, once_per_leg) and a Trial with task content."""

from __future__ import annotations

from ocu_server.arena import load_arena
from ocu_server.experiment.session import drain_pending
from ocu_server.tasks.prompts import DefaultTaskContent, TaskManager, attach_task_content
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial

FP = {"floor_plan_B": "floor_plan"}


def test_on_leg_from_only_on_that_leg() -> None:
    arena = load_arena("usar_office")  # route A B C D A
    leg = [1]
    tm = TaskManager(content=DefaultTaskContent(0, arena))
    tm.set_route(arena, lambda: leg[0])
    assert tm.on_regions(1.0, FP) is None  # leg A -> B: entering office B, no prompt
    assert tm.on_regions(2.0, {}) is None
    leg[0] = 2  # B reached: leg B -> C
    p = tm.on_regions(3.0, FP)
    assert p is not None and p.kind == "floor_plan" and p.to_dict()["content"]["area"] == "B"
    assert tm.answer(4.0, {"victims": [], "hazards": [], "path": []}) == (p, None)
    tm.on_regions(5.0, {})
    assert tm.on_regions(6.0, FP) is None  # once per leg


def test_once_per_leg_rearms_on_the_next_leg() -> None:
    arena = load_arena("sim_maze")  # route A B A, one mental-rotation region
    leg = [1]
    tm = TaskManager(content=DefaultTaskContent(0, arena))
    tm.set_route(arena, lambda: leg[0])
    mr = {"secondary_task": "mental_rotation"}
    p1 = tm.on_regions(1.0, mr)
    assert p1 is not None
    tm.answer(2.0, {"end": True})
    tm.on_regions(3.0, {})
    assert tm.on_regions(4.0, mr) is None  # same leg
    tm.on_regions(5.0, {})
    leg[0] = 2
    p2 = tm.on_regions(6.0, mr)
    assert p2 is not None and p2.id == "task-2"
    assert p2.content != p1.content  # a new series per prompt


def test_trial_with_content_and_manual_trigger() -> None:
    arena = load_arena("training")
    trial = Trial(arena, TrialConfig(mode="teleop", localisation="truth"), seed=4)
    attach_task_content(trial)
    drain_pending(trial)
    trial.trigger_task("mental_rotation")
    evs = drain_pending(trial)  # Trial.trigger_task's event would be lost by the next step
    assert [e.type for e in evs] == ["task_prompt"]
    assert len(evs[0].data["content"]["cards"]) == 10
    pid = evs[0].data["id"]
    from ocu_server.trial.types import OperatorInput
    out = trial.step(OperatorInput(task_answer={"id": pid, "item": 0, "response": "same"}))
    assert [e.type for e in out if e.type.startswith("task")] == ["task_answer"]
    out = trial.step(OperatorInput(task_answer={"id": pid, "item": 0, "response": "same"}))
    refused = [e for e in out if e.type == "task_answer_refused"]
    assert refused and "already answered" in refused[0].data["reason"]
    assert trial.tasks.current is not None
