"""The SQLite store: schema, planning, order enforcement, bad input (nothing written),
recovery of running trials, export."""

from __future__ import annotations

import csv
import os
import socket
import sqlite3
from pathlib import Path
from typing import Any

import pytest

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.export import EXPORT_TABLES, export_study
from ocu_server.experiment.store import MIGRATIONS, Store, to_json
from ocu_server.experiment.study import parse_study

STUDY: dict[str, Any] = {
    "name": "s", "arena": "training",
    "conditions": [{"name": "HI", "mode": "hi"}, {"name": "MI", "mode": "mi"},
                   {"name": "RI", "mode": "ri"}],
    "training": {"arena": "training", "time_limit_s": 100, "max_collisions": 0,
                 "max_attempts": 2},
}
TLX = {"ratings": {"mental": 50, "physical": 10, "temporal": 30, "performance": 20,
                   "effort": 40, "frustration": 5}}


def _snapshot(store: Store) -> dict[str, list[tuple[Any, ...]]]:
    out = {}
    for table in ("studies", "participants", "trials", "events", "samples", "task_items",
                  "task_answers", "questionnaires"):
        out[table] = store.conn.execute(f"SELECT * FROM {table}").fetchall()
    return out


@pytest.fixture()
def store(tmp_path: Path) -> Store:
    s = Store(tmp_path / "db.sqlite3")
    s.create_study(parse_study(STUDY))
    return s


def _end_training(store: Store, tid: int, t_end: float, collisions: int = 0) -> None:
    evs = [(i, 1.0, "collision", "{}") for i in range(collisions)]
    evs.append((collisions, t_end, "trial_end", to_json({"completed": True})))
    store.append_log(tid, [], evs)
    store.finish_trial(tid, "completed")


def test_schema_version_and_wal(tmp_path: Path) -> None:
    s = Store(tmp_path / "x" / "db.sqlite3")
    assert s.schema_version == len(MIGRATIONS)
    assert s.conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    s.close()
    s2 = Store(tmp_path / "x" / "db.sqlite3")  # reopening applies nothing new
    assert s2.schema_version == len(MIGRATIONS)
    s2.conn.execute(f"PRAGMA user_version = {len(MIGRATIONS) + 5}")
    s2.close()
    with pytest.raises(StudyError, match="newer"):
        Store(tmp_path / "x" / "db.sqlite3")


def test_register_plans_counterbalanced_trials(store: Store) -> None:
    p0 = store.register_participant("s", "P00")
    p1 = store.register_participant("s", "P01")
    assert (p0.index, p1.index) == (0, 1)
    assert [t.condition for t in store.list_trials("s", "P00")] == \
        ["training", "HI", "MI", "RI"]
    assert [t.condition for t in store.list_trials("s", "P01")] == \
        ["training", "MI", "RI", "HI"]
    assert all(t.status == "planned" for t in store.list_trials("s"))


def test_order_is_enforced_and_training_retried(store: Store) -> None:
    store.register_participant("s", "P00")
    trials = store.list_trials("s", "P00")
    before = _snapshot(store)
    with pytest.raises(StudyError) as ei:
        store.start_trial(trials[1].id, seed=1)
    assert ei.value.code == "out_of_order"
    assert _snapshot(store) == before
    tr = store.next_trial("s", "P00")
    assert tr is not None and tr.kind == "training"
    store.start_trial(tr.id, seed=1)
    _end_training(store, tr.id, t_end=50.0, collisions=1)  # a collision: not passed
    done = store.get_trial(tr.id)
    assert done.status == "completed" and done.passed is False
    retry = store.next_trial("s", "P00")
    assert retry is not None and retry.kind == "training" and retry.attempt == 2
    with pytest.raises(StudyError, match=r"out_of_order|not done"):
        store.start_trial(trials[1].id, seed=1)
    store.start_trial(retry.id, seed=2)
    _end_training(store, retry.id, t_end=60.0)
    assert store.get_trial(retry.id).passed is True
    nxt = store.next_trial("s", "P00")
    assert nxt is not None and nxt.condition == "HI"


def test_bad_inputs_write_nothing(store: Store) -> None:
    store.register_participant("s", "P00")
    before = _snapshot(store)
    cases: list[tuple[str, Any]] = [
        ("unknown_participant", lambda: store.get_participant("s", "nobody")),
        ("unknown_study", lambda: store.register_participant("nope", "P9")),
        ("bad_participant_code", lambda: store.register_participant("s", "Jane Doe")),
        ("participant_exists", lambda: store.register_participant("s", "P00")),
        ("study_exists", lambda: store.create_study(parse_study(STUDY))),
        ("unknown_trial", lambda: store.start_trial(9999, seed=1)),
    ]
    for code, fn in cases:
        with pytest.raises(StudyError) as ei:
            fn()
        assert ei.value.code == code, code
        assert "\n" not in str(ei.value)
    assert _snapshot(store) == before


def test_second_running_trial_refused(store: Store) -> None:
    store.register_participant("s", "P00")
    trials = store.list_trials("s", "P00")
    store.start_trial(trials[0].id, seed=1)
    before = _snapshot(store)
    with pytest.raises(StudyError) as ei:
        store.start_trial(trials[1].id, seed=1, force=True)
    assert ei.value.code == "trial_running"
    with pytest.raises(StudyError) as ei:
        store.start_trial(trials[0].id, seed=1)
    assert ei.value.code == "bad_status"
    assert _snapshot(store) == before


def test_tlx_validation_writes_nothing(store: Store) -> None:
    store.register_participant("s", "P00")
    tr = store.list_trials("s", "P00")[0]
    store.start_trial(tr.id, seed=1)
    with pytest.raises(StudyError) as ei:  # not finished yet
        store.save_tlx(tr.id, TLX)
    assert ei.value.code == "bad_status"
    _end_training(store, tr.id, 10.0)
    before = _snapshot(store)
    bad: Any
    for bad in ({"ratings": {**TLX["ratings"], "effort": 120}},
                {"ratings": {**TLX["ratings"], "effort": 42}}, {"ratings": {}}, "junk"):
        with pytest.raises(StudyError) as ei:
            store.save_tlx(tr.id, bad)
        assert ei.value.code == "bad_tlx"
    assert _snapshot(store) == before
    assert store.save_tlx(tr.id, TLX).raw == pytest.approx(155 / 6)
    with pytest.raises(StudyError, match="already has"):
        store.save_tlx(tr.id, TLX)


def test_failed_flush_is_rolled_back(store: Store) -> None:
    store.register_participant("s", "P00")
    tr = store.list_trials("s", "P00")[0]
    store.start_trial(tr.id, seed=1)
    store.append_log(tr.id, [], [(0, 0.5, "noise", "{}")])
    before = _snapshot(store)
    with pytest.raises(sqlite3.IntegrityError):  # duplicate event seq mid-batch
        store.append_log(tr.id, [], [(1, 0.6, "noise", "{}"), (0, 0.7, "noise", "{}")])
    assert _snapshot(store) == before


def test_running_trial_of_dead_owner_becomes_incomplete(tmp_path: Path) -> None:
    path = tmp_path / "db.sqlite3"
    s = Store(path)
    s.create_study(parse_study(STUDY))
    s.register_participant("s", "P00")
    tr = s.list_trials("s", "P00")[0]
    s.start_trial(tr.id, seed=1)
    s.append_log(tr.id, [], [(0, 0.5, "noise", "{}")])
    # Same process: its own running trial is not touched on reopen.
    assert Store(path).recovered == []
    # A dead owner process on this host (pid 999999999 does not exist).
    s.conn.execute("UPDATE trials SET owner = ? WHERE id = ?",
                   (f"999999999@{socket.gethostname()}#0", tr.id))
    s2 = Store(path)
    assert s2.recovered == [tr.id]
    assert Store(path).recovered == []
    got = s2.get_trial(tr.id)
    assert got.status == "incomplete" and "interrupted" in str(got.end_reason)
    assert s2.counts(tr.id)["events"] == 1  # its log is kept
    retry = s2.retry_trial(tr.id)
    assert retry.status == "planned" and retry.attempt == 2
    assert s2.next_trial("s", "P00") == retry


def test_export_csv_and_parquet(store: Store, tmp_path: Path) -> None:
    store.register_participant("s", "P00")
    tr = store.list_trials("s", "P00")[0]
    store.start_trial(tr.id, seed=1)
    _end_training(store, tr.id, 12.0)
    store.save_tlx(tr.id, TLX)
    files = export_study(store, "s", tmp_path / "out", "csv")
    assert [f.name for f in files] == [f"s_{t}.csv" for t in EXPORT_TABLES]
    with (tmp_path / "out" / "s_metrics.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    by = {r["metric"]: r["value"] for r in rows}
    assert by["completion_time_s"] == "12.0" and by["score_s"] == "12.0"
    assert {r["participant"] for r in rows} == {"P00"}
    with (tmp_path / "out" / "s_tlx.csv").open() as fh:
        tlx = {r["scale"]: r["value"] for r in csv.DictReader(fh)}
    assert tlx["effort"] == "40" and float(tlx["raw_tlx"]) == pytest.approx(155 / 6)
    try:
        import pyarrow.parquet as pq
    except ImportError:
        with pytest.raises(StudyError, match="pyarrow"):
            export_study(store, "s", tmp_path / "pq", "parquet")
    else:
        export_study(store, "s", tmp_path / "pq", "parquet")
        t = pq.read_table(tmp_path / "pq" / "s_metrics.parquet")
        assert t.num_rows == len(rows)


def test_parquet_without_pyarrow_is_a_clear_error(store: Store, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    with pytest.raises(StudyError) as ei:
        export_study(store, "s", tmp_path / "pq", "parquet")
    assert ei.value.code == "export_format" and "pyarrow" in ei.value.message
    assert not (tmp_path / "pq").exists()


def test_reused_pid_is_recovered(tmp_path: Path) -> None:
    """A restarted server with the same pid (pid 1 in a container) still recovers the trial."""
    s = Store(tmp_path / "db.sqlite3")
    s.create_study(parse_study(STUDY))
    s.register_participant("s", "P00")
    tr = s.list_trials("s", "P00")[0]
    s.start_trial(tr.id, seed=1)
    s.conn.execute("UPDATE trials SET owner = ? WHERE id = ?",
                   (f"{os.getpid()}@{socket.gethostname()}#earlier", tr.id))
    assert Store(tmp_path / "db.sqlite3").recovered == [tr.id]
