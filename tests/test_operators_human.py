"""The simulated human operator driving real Trials (training arena, sim_maze, usar_office)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from ocu_server.arena import Arena, load_arena
from ocu_server.operators.human import HumanOperator
from ocu_server.operators.params import OperatorParams
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.runner import OPERATOR_KINDS, make_operator, run_trial
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import Event

QUIET: dict[str, Any] = {  # no spontaneous switches, no detours: behaviour under test only
    "switching": {"switch_rate_per_min": 0.0},
    "exploration": {"detour_rate_per_min": 0.0},
}


def _params(**groups: dict[str, Any]) -> OperatorParams:
    data: dict[str, Any] = {k: dict(v) for k, v in QUIET.items()}
    for name, values in groups.items():
        data.setdefault(name, {}).update(values)
    return OperatorParams.model_validate(data)


@pytest.fixture(scope="module")
def training() -> Arena:
    return load_arena("training")


def _run_with_task(arena: Arena, mode: str, params: OperatorParams, seed: int,
                   task_at_s: float, until_s: float) -> tuple[HumanOperator, list[Event]]:
    """Step a Trial with the operator; the experimenter starts a secondary task at
    ``task_at_s`` (so it happens early on the short training route)."""
    trial = Trial(arena, TrialConfig(mode=mode, max_time_s=until_s), seed=seed)
    op = HumanOperator(arena, params, np.random.default_rng(seed))
    events: list[Event] = []
    triggered = False
    while not trial.ended:
        if not triggered and trial.t >= task_at_s:
            trial.trigger_task("mental_rotation")  # delivered with the next tick's events
            triggered = True
        events = trial.step(op.act(trial.snapshot(), events))
    return op, list(trial.events)


def test_operators_human_is_registered_and_deterministic(training: Arena) -> None:
    assert "human" in OPERATOR_KINDS
    cfg = TrialConfig(mode="teleop")
    runs = [run_trial(training, cfg, make_operator("human", training, 4), 4, max_time_s=20.0)
            for _ in range(2)]
    a, b = runs
    assert a.summary["path_length_m"] > 2.0
    for k in ("path_length_m", "collisions", "sim_time_s", "leg_times_s"):
        assert a.summary[k] == b.summary[k]
    assert [e.to_dict() for e in a.events] == [e.to_dict() for e in b.events]
    other = run_trial(training, cfg, make_operator("human", training, 5), 5, max_time_s=20.0)
    assert other.summary["path_length_m"] != a.summary["path_length_m"]


def test_operators_human_completes_training_in_teleop(training: Arena) -> None:
    op = HumanOperator(training, OperatorParams(), np.random.default_rng(1))
    res = run_trial(training, TrialConfig(mode="teleop"), op, 1, max_time_s=900.0)
    s = res.summary
    assert s["completed"]
    assert s["collisions"] <= 1
    # the secondary task of the training course was answered, card by card or as a series
    tasks = s["secondary_tasks"]
    assert len(tasks) == 1 and tasks[0]["t_end"] is not None
    duration = tasks[0]["t_end"] - tasks[0]["t_start"]
    assert 20.0 < duration < 60.0  # 10 cards of 1 s + angle / 60 deg/s + 0.5 s


def test_operators_human_completes_sim_maze_in_teleop() -> None:
    arena = load_arena("sim_maze")
    params = _params()
    op = HumanOperator(arena, params, np.random.default_rng(3))
    # teleoperation needs no localisation: the true pose keeps the test fast
    cfg = TrialConfig(mode="teleop", localisation="truth")
    res = run_trial(arena, cfg, op, 3, max_time_s=900.0)
    s = res.summary
    assert s["completed"]
    assert s["collisions"] <= 2
    assert len(s["secondary_tasks"]) == 2
    # the driven route is about the length of the map's shortest A -> B -> A (~125 m)
    assert 115.0 < s["path_length_m"] < 150.0


def test_operators_human_sees_the_unmapped_box() -> None:
    """usar_office: a box not in the map narrows the door to B; the person sees it in the scan,
    plans around it and gets through."""
    arena = load_arena("usar_office")
    op = HumanOperator(arena, _params(), np.random.default_rng(3))
    cfg = TrialConfig(mode="teleop", laser_noise=False, weak_comms=False)
    trial = Trial(arena, cfg, seed=3)
    events: list[Event] = []
    while trial.route_index < 2 and trial.t < 120.0:
        events = trial.step(op.act(trial.snapshot(), events))
    assert trial.route_index >= 2  # B reached
    assert op.private_map.marked_cells > 0 and op.stats.obstacle_replans > 0
    box = arena.scenario.obstacles[0].rect
    assert box is not None
    ix, iy = arena.static_map.world_to_cell(np.array([(box[0] + box[2]) / 2]),
                                            np.array([box[1] + 0.01]))
    assert arena.static_map.data[iy[0], ix[0]] == 0  # not in the static map ...
    marked = op.private_map.map.data != arena.static_map.data
    ys, xs = np.nonzero(marked)
    wx, wy = arena.static_map.cell_to_world(xs, ys)
    # ... and what was marked lies on the box's faces
    assert np.all((wx > box[0] - 0.1) & (wx < box[2] + 0.1)
                  & (wy > box[1] - 0.1) & (wy < box[3] + 0.1))
    assert trial.body.collisions <= 1


def test_operators_human_hi_delegates_during_the_task(training: Arena) -> None:
    params = _params(switching={"preferred_loa": "teleoperation", "delegate_delay_s": 1.5,
                                "resume_delay_s": 0.5, "delegate_for_tasks": True},
                     attention={"items_per_series": 3, "card_base_s": 0.5,
                                "card_time_cv": 0.1, "resumption_lag_s": 0.5})
    op, events = _run_with_task(training, "hi", params, 5, task_at_s=3.0, until_s=60.0)
    prompt = next(e for e in events if e.type == "task_prompt")
    answers = [e for e in events if e.type == "task_answer"]
    assert answers, "the task was answered"
    done = answers[-1].t
    switches = [e for e in events if e.type == "loa_changed"]
    assert all(e.data["initiator"] == "operator" for e in switches)
    to_auto = [e for e in switches if e.data["new"] == "autonomy"]
    assert to_auto and prompt.t < to_auto[0].t <= prompt.t + 2.0
    back = [e for e in switches if e.data["new"] == "teleoperation" and e.t >= done]
    assert back and back[0].t <= done + 1.5
    assert op.stats.tasks_answered >= 1


def test_operators_human_mi_busy_person_keeps_emics_and_takes_back_after_resuming(
        training: Arena) -> None:
    """Letting go of the stick for a task makes EMICS switch to autonomy; the busy person keeps
    it (it agrees with what they want then) and, preferring teleoperation, switches back only
    after the task plus the resumption lag and the button press."""
    lag, press = 1.5, 0.5
    params = _params(switching={"preferred_loa": "teleoperation", "delegate_for_tasks": False,
                                "resume_delay_s": press},
                     attention={"items_per_series": 4, "card_base_s": 0.5,
                                "card_time_cv": 0.1, "resumption_lag_s": lag,
                                "drive_during_task": False})
    op, events = _run_with_task(training, "mi", params, 6, task_at_s=3.0, until_s=60.0)
    switches = [e for e in events if e.type == "loa_changed"]
    emics = [e for e in switches if e.data["initiator"] == "emics"]
    assert emics, "EMICS switched while the person was busy"
    done = [e.t for e in events if e.type == "task_answer"]
    assert done
    end = done[-1]
    ops = [o for o in switches if o.data["initiator"] == "operator"]
    assert not [o for o in ops if o.t < end]  # nothing by the operator during the task
    back = [o for o in ops if o.data["new"] == "teleoperation"]
    assert back and end + lag + press - 0.1 <= back[0].t <= end + lag + press + 0.15
    assert op.stats.emics_reverted == 0


def test_operators_human_reverts_an_emics_switch_it_disagrees_with(training: Arena) -> None:
    """A free person who prefers teleoperation and sees no trouble reverts EMICS's hand-over
    to autonomy after the revert delay (the compliance mechanism, no probability)."""
    params = _params(switching={"preferred_loa": "teleoperation"},
                     compliance={"revert_delay_s": 2.0, "revert_delay_sd_s": 0.0})
    trial = Trial(training, TrialConfig(mode="mi", laser_noise=False), seed=2)
    op = HumanOperator(training, params, np.random.default_rng(2))
    events: list[Event] = []
    for _ in range(40):
        events = trial.step(op.act(trial.snapshot(), events))
    ev = Event(t=trial.t, type="loa_changed",
               data={"initiator": "emics", "previous": "teleoperation", "new": "autonomy"})
    op.act(trial.snapshot(), [ev])
    assert op.stats.emics_reverted == 1
    assert op._pending is not None and op._pending.loa == "teleoperation"
    assert op._pending.t_due == pytest.approx(ev.t + 2.0)


def test_operators_human_detours_lengthen_the_path(training: Arena) -> None:
    lengths: dict[float, float] = {}
    for rate in (0.0, 8.0):
        params = _params(exploration={"detour_rate_per_min": rate, "detour_distance_m": 1.2,
                                      "min_offset_m": 0.6, "dwell_s": 1.0})
        op = HumanOperator(training, params, np.random.default_rng(8))
        res = run_trial(training, TrialConfig(mode="teleop"), op, 8, max_time_s=120.0)
        assert res.summary["completed"]
        lengths[rate] = res.summary["path_length_m"]
        if rate > 0.0:
            assert op.stats.detours >= 1
    assert lengths[8.0] > lengths[0.0] + 0.5


def test_operators_human_answers_mental_rotation_cards(training: Arena) -> None:
    """With task content the person answers card by card, right except for the error rate."""
    from ocu_server.tasks.mental_rotation import card_truth
    from ocu_server.tasks.prompts import attach_task_content

    params = _params(attention={"error_rate": 0.0, "card_base_s": 0.5, "card_time_cv": 0.2})
    trial = Trial(training, TrialConfig(mode="teleop", localisation="truth",
                                        max_time_s=120.0), seed=9)
    attach_task_content(trial)
    op = HumanOperator(training, params, np.random.default_rng(9))
    events: list[Event] = []
    while not trial.ended:
        events = trial.step(op.act(trial.snapshot(), events))
    prompt = trial.tasks.history[0]
    assert prompt.content is not None and prompt.t_end is not None
    cards = prompt.content["cards"]
    assert len(prompt.answers) == len(cards) == 10
    responses = {a["item"]: a["response"] for a in prompt.answers}
    assert all(responses[i] == card_truth(c) for i, c in enumerate(cards))
    times = [e.t for e in trial.events if e.type == "task_answer"]
    assert np.all(np.diff(times) >= 0.8 - 1e-9)  # one card at a time, each at least 0.8 s
    # each card: 0.5 s + angle / 60 deg/s + 0.5 s (Shepard & Metzler), log-normal spread
    from ocu_server.operators.task_model import card_angle_deg
    expected = sum(1.0 + (card_angle_deg(c) or 0.0) / 60.0 for c in cards)
    assert expected * 0.6 < prompt.t_end - prompt.t_start < expected * 1.5 + 3.0
