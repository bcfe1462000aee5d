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


# -- recorded scans and plans ------------------------------------------------------------------
def test_scan_blobs_round_trip() -> None:
    from ocu_server.experiment.scans import NO_RETURN, decode_ranges, encode_ranges

    r = np.array([0.024, 1.234, 29.999, 30.0, np.inf, np.nan, 700.0, 0.0])
    blob = encode_ranges(r, range_max=30.0)
    assert len(blob) == 2 * len(r)
    assert np.frombuffer(blob, "<u2")[3] == NO_RETURN
    back = decode_ranges(blob)
    assert back[:3].tolist() == [0.02, 1.23, 30.0]
    assert np.isposinf(back[3:6]).all()  # range_max, inf and NaN: no return (REP-117 +Inf)
    assert np.isposinf(back[6])  # beyond range_max: no return
    assert back[7] == 0.0
    assert decode_ranges(encode_ranges(r, 30.0, step=3)).size == 3


def _scan_state(tick: int, path_version: int = 0, path: np.ndarray | None = None) -> TrialState:
    from dataclasses import replace

    from ocu_server.trial.types import ScanSnapshot

    t_scan = (tick - tick % 2) * 0.05  # 10 Hz laser at 20 Hz simulation
    ranges = np.full(1081, 30.0)
    ranges[:500] = 1.0 + 0.001 * np.arange(500)
    scan = ScanSnapshot(t=t_scan, angle_min=-2.356, angle_increment=0.00436, range_max=30.0,
                        ranges=ranges, laser_pose=Pose2D(0.1 * tick - 0.15, 1.0, 0.5))
    return replace(_state(tick), scan=scan, path_version=path_version, path=path)


def test_recorder_keeps_decimated_scans(store: Store) -> None:
    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0)
    for k in range(1, 41):
        rec.record(_scan_state(k))
    rec.finish("completed")
    scans = store.load_scans(tid)
    assert [sc.t for sc in scans] == pytest.approx([0.1 * i for i in range(21)])
    sc = scans[3]
    assert sc.ranges.shape == (271,) and sc.angle_increment == pytest.approx(4 * 0.00436)
    assert sc.ranges[0] == 1.0 and sc.ranges[100] == pytest.approx(1.4)
    assert np.isposinf(sc.ranges[130:]).all()  # beams 520.. had no return
    assert sc.laser_y == 1.0 and sc.laser_theta == 0.5
    assert store.blob_bytes(tid)["scans"] == 21 * 271 * 2


def test_recorder_scan_rate_and_off_switch(store: Store) -> None:
    from ocu_server.experiment.scans import RecordingConfig

    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0,
                        recording=RecordingConfig(scan_rate_hz=2.5, scan_beam_step=1))
    for k in range(1, 41):
        rec.record(_scan_state(k))
    rec.finish("completed")
    scans = store.load_scans(tid)
    assert [round(sc.t, 6) for sc in scans] == [0.0, 0.4, 0.8, 1.2, 1.6, 2.0]
    assert scans[0].ranges.size == 1081

    store.register_participant("r", "P2")
    tr = store.next_trial("r", "P2")
    assert tr is not None
    store.start_trial(tr.id, seed=1)
    off = TrialRecorder(store, tr.id, recording=RecordingConfig(scans=False, plans=False))
    for k in range(1, 11):
        off.record(_scan_state(k, path_version=k, path=np.zeros((3, 2))))
    off.finish("completed")
    assert store.counts(tr.id)["scans"] == 0 and store.counts(tr.id)["plans"] == 0
    assert store.counts(tr.id)["samples"] == 10


def test_recorder_keeps_plans_when_they_change(store: Store) -> None:
    tid = _running(store)
    rec = TrialRecorder(store, tid, wall_clock=lambda: 0.0)
    path_a = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.2]])
    path_b = np.array([[0.5, 0.0], [2.0, 1.0]])
    # 3 s at 20 Hz; at most one plan a second (the default): version 1 (0.5 s) is replaced by
    # version 2 (0.6 s) before it is due, version 4 (2.75 s) is kept by finish()
    for k in range(1, 61):
        version, path = (0, None) if k < 10 else (1, path_a) if k < 12 else (2, path_b)
        if k >= 50:
            version, path = (3, None) if k < 55 else (4, path_a)
        rec.record(_scan_state(k, version, path))
    rec.finish("completed")
    plans = store.load_plans(tid)
    assert [p[2] for p in plans] == [0, 2, 3, 4]
    assert [round(p[1], 6) for p in plans] == [0.05, 0.6, 2.5, 2.75]  # when each plan appeared
    assert plans[1][3] == pytest.approx(path_b)  # float32 in the store
    assert plans[0][3].shape == (0, 2) and plans[2][3].shape == (0, 2)  # no plan

    from ocu_server.experiment.replay import TrialPlayback

    pb = TrialPlayback(store, tid)
    frames = list(pb.frames())
    assert len(frames) == 60
    assert frames[0].plan is None and frames[30].plan == pytest.approx(path_b)
    assert frames[50].plan is None and frames[-1].plan == pytest.approx(path_a)
    assert frames[4].scan is not None and frames[4].scan.t == pytest.approx(0.2)
    assert frames[4].pose == (0.5, 1.0, 0.5)


def test_plan_simplified_within_tolerance() -> None:
    from ocu_server.experiment.scans import decode_plan, encode_plan

    xs = np.linspace(0.0, 5.0, 101)  # a straight grid path with an L turn: 4 corners kept
    path = np.concatenate([np.column_stack([xs, 0.003 * np.sin(40 * xs)]),
                           np.column_stack([np.full(50, 5.0), np.linspace(0.1, 5.0, 50)])])
    back = decode_plan(encode_plan(path, tolerance=0.01))
    assert len(back) < 10
    assert back[0] == pytest.approx(path[0]) and back[-1] == pytest.approx(path[-1])
    assert len(decode_plan(encode_plan(path))) == len(path)  # tolerance 0: every point


@pytest.mark.parametrize("recording", [{}, {"scans": False}])
def test_study_recording_setting_reaches_the_recorder(recording: dict[str, object]) -> None:
    from ocu_server.experiment.session import prepare_trial
    from ocu_server.trial.types import NO_INPUT

    s = Store(":memory:")
    s.create_study(parse_study({"name": "r", "training": None, "arena": "training",
                                "conditions": [{"name": "HI", "mode": "hi"}],
                                "recording": recording}))
    s.register_participant("r", "P1")
    tr = s.next_trial("r", "P1")
    assert tr is not None
    run = prepare_trial(s, tr.id, simulated=True)
    for _ in range(10):
        run.recorder.record(run.trial.snapshot(), run.trial.step(NO_INPUT))
    run.recorder.finish("aborted", "test")
    assert s.counts(tr.id)["scans"] == (0 if recording else 5)  # laser at 10 Hz


def test_study_recording_block_is_validated() -> None:
    with pytest.raises(StudyError, match="recording"):
        parse_study({"name": "r", "conditions": [{"name": "HI", "mode": "hi"}],
                     "recording": {"scan": False}})


def test_version_1_database_gains_the_scan_tables(tmp_path: Path) -> None:
    """A database written before scans were recorded opens, migrates, and its trials export."""
    import sqlite3

    from ocu_server.experiment.store import MIGRATIONS

    db = tmp_path / "old.sqlite3"
    conn = sqlite3.connect(db)
    conn.executescript(MIGRATIONS[0] + "; PRAGMA user_version = 1;")
    conn.close()
    s = Store(db)
    assert s.schema_version == len(MIGRATIONS) >= 2
    s.create_study(parse_study({"name": "r", "training": None,
                                "conditions": [{"name": "HI", "mode": "hi"}]}))
    s.register_participant("r", "P1")
    tr = s.next_trial("r", "P1")
    assert tr is not None
    s.start_trial(tr.id, seed=1)
    assert s.load_scans(tr.id) == [] and s.load_plans(tr.id) == []
    assert s.counts(tr.id)["scans"] == 0
