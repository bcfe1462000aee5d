"""TrialRecorder: commit cadence (simulated and wall time), task rows, marks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.recorder import TrialRecorder
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.tasks.mental_rotation import card_truth, make_series
from ocu_server.trial.types import Event, TrialState


def _state(tick: int, dt: float = 0.05) -> TrialState:
    p = Pose2D(0.1 * tick, 1.0, 0.5)
    return TrialState(tick=tick, t=tick * dt, pose=p, pose_estimate=p, velocity=Twist2D(0, 0),
                      cmd=Twist2D(0.3, 0.1), expert_cmd=None, loa="teleoperation", mode="hi",
                      goal=None, goal_status="idle", path=None, path_version=0, scan=None,
                      error=0.0, error_ema=0.0, switcher=None, collisions=0, in_contact=False,
                      active_regions=("a", "b"), noise_active=False,
                      comms={"latency_ms": 400.0, "jitter_ms": 1.0, "drop_rate": 0.0},
                      route_index=0, completed=False)


@pytest.fixture()
def store() -> Store:
    s = Store(":memory:")
    s.create_study(parse_study({"name": "r", "training": None,
                                "conditions": [{"name": "HI", "mode": "hi"}]}))
    s.register_participant("r", "P1")
    return s


def _running(store: Store) -> int:
    tr = store.next_trial("r", "P1")
    assert tr is not None
    store.start_trial(tr.id, seed=3)
    return tr.id


def test_recorder_refuses_trial_not_running(store: Store) -> None:
    tr = store.next_trial("r", "P1")
    assert tr is not None
    with pytest.raises(StudyError, match="start it first"):
        TrialRecorder(store, tr.id)


def test_commits_every_simulated_second(store: Store) -> None:
    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0)
    flushed = [k for k in range(1, 61) if rec.record(_state(k))]
    assert flushed == [20, 40, 60]  # t = 1, 2, 3 s
    assert store.counts(tid)["samples"] == 60
    log = store.load_log(tid)
    assert log.samples["region"][0] == "a,b" and log.samples["comms_delay_ms"][0] == 400.0
    assert np.isnan(log.samples["expert_v"][0]) and log.samples["cmd_v"][0] == 0.3


def test_commits_every_wall_second_when_simulation_is_slow(store: Store) -> None:
    tid = _running(store)
    wall = [0.0]
    rec = TrialRecorder(store, tid, wall_clock=lambda: wall[0])
    assert not rec.record(_state(1, dt=0.001))
    wall[0] = 1.2  # the simulation crawls (paused/slow server): wall time forces the commit
    assert rec.record(_state(2, dt=0.001))
    assert store.counts(tid)["samples"] == 2


def test_task_rows_and_marks(store: Store) -> None:
    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0)
    cards = make_series(np.random.default_rng(2))
    truth = [card_truth(c) for c in cards]
    wrong = "same" if truth[0] == "different" else "different"
    rec.record(_state(1), [Event(0.05, "task_prompt", {"id": "task-1", "kind": "mental_rotation",
                                                       "region": "r1",
                                                       "content": {"cards": cards}})])
    rec.record(_state(2), [Event(0.1, "task_answer", {"id": "task-1", "kind": "mental_rotation",
                                                      "answer": {"item": 0, "response": wrong}})])
    rec.mark(0.1, "task_end", note="by hand")
    rec.finish("aborted", "experimenter")
    log = store.load_log(tid)
    assert [it["truth"] for it in log.task_items] == truth
    assert log.task_answers[0]["correct"] is False and log.task_answers[0]["item_index"] == 0
    assert log.events[-1]["type"] == "mark" and log.events[-1]["label"] == "task_end"
    tr = store.get_trial(tid)
    assert tr.status == "aborted" and tr.end_reason == "experimenter"
    assert tr.sim_time_s == pytest.approx(0.1)


def test_mcap_export(store: Store, tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    from ocu_server.experiment.mcap_export import export_trial_mcap

    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0)
    for k in range(1, 21):
        rec.record(_state(k), [Event(k * 0.05, "noise", {"on": True})] if k == 5 else [])
    rec.finish("completed")
    out = export_trial_mcap(store, tid, tmp_path / "t.mcap")
    with out.open("rb") as fh:
        topics = [ch.topic for _, ch, _ in make_reader(fh).iter_messages()]
    assert topics.count("/robot/pose") == 20 and topics.count("/ocu/events") == 1
