"""Metrics computed from a hand-built log equal hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from ocu_server.experiment.metrics import (
    MetricsConfig,
    conflicts_for_control,
    format_metrics_table,
    loa_time_fractions,
    study_metrics,
    tidy_rows,
    trial_metrics,
)
from ocu_server.experiment.store import SAMPLE_COLUMNS, Store, to_json
from ocu_server.experiment.study import parse_study
from ocu_server.tasks.mental_rotation import MentalRotationConfig, card_truth, make_series

DT = 0.05


def _loa_at(t: float) -> str:
    if t <= 4.0 + 1e-9:
        return "teleoperation"
    if t <= 7.0 + 1e-9:
        return "autonomy"
    if t <= 9.0 + 1e-9:
        return "teleoperation"
    return "autonomy"


def _sample(tick: int) -> tuple[object, ...]:
    t = round(tick * DT, 9)
    row: dict[str, object] = dict.fromkeys(SAMPLE_COLUMNS, 0.0)
    row.update(tick=tick, t=t, x=t * 0.1, y=0.0, loa=_loa_at(t), noise=0, region="",
               in_contact=0, collisions=0, comms_delay_ms=None, expert_v=None, expert_w=None)
    return tuple(row[c] for c in SAMPLE_COLUMNS)


def _change(t: float, who: str, prev: str, new: str) -> tuple[str, float, dict[str, object]]:
    return ("loa_changed", t, {"initiator": who, "previous": prev, "new": new, "reason": "x"})


@pytest.fixture()
def logged() -> tuple[Store, int, list[str]]:
    store = Store(":memory:")
    store.create_study(parse_study({"name": "m", "training": None,
                                    "conditions": [{"name": "MI", "mode": "mi"}]}))
    store.register_participant("m", "P1")
    tr = store.next_trial("m", "P1")
    assert tr is not None
    store.start_trial(tr.id, seed=1, simulated=True)
    cards = make_series(np.random.default_rng(0), MentalRotationConfig(n_same=2, n_mirror=2))
    truth: list[str] = [card_truth(c) for c in cards]
    wrong = "same" if truth[1] == "different" else "different"
    evs = [
        ("task_prompt", 2.0, {"id": "task-1", "kind": "mental_rotation", "n_items": 4,
                              "content": {"cards": cards}}),
        ("task_answer", 3.0, {"id": "task-1", "answer": {"item": 0, "response": truth[0]}}),
        _change(4.0, "operator", "teleoperation", "autonomy"),
        ("task_answer", 4.0, {"id": "task-1", "answer": {"item": 1, "response": wrong}}),
        ("task_answer", 5.0, {"id": "task-1", "answer": {"item": 2, "response": truth[2]}}),
        ("collision", 5.5, {"count": 1}),
        ("task_answer", 6.0, {"id": "task-1", "answer": {"item": 3, "response": truth[3]}}),
        _change(7.0, "emics", "autonomy", "teleoperation"),
        ("collision", 8.0, {"count": 2}),
        _change(9.0, "operator", "teleoperation", "autonomy"),
        ("trial_end", 10.0, {"completed": True, "reason": "route completed"}),
    ]
    events = [(i, t, ty, to_json(d)) for i, (ty, t, d) in enumerate(evs)]
    items = [("task-1", "mental_rotation", i, 2.0, None, to_json(c), truth[i])
             for i, c in enumerate(cards)]
    samples = [_sample(k) for k in range(1, 201)]
    store.append_log(tr.id, samples[:100], events[:6], items)
    store.append_log(tr.id, samples[100:], events[6:])
    store.finish_trial(tr.id, "completed")
    ratings = {"mental": 50, "physical": 10, "temporal": 30, "performance": 20, "effort": 40,
               "frustration": 5}
    store.save_tlx(tr.id, {"ratings": ratings})
    return store, tr.id, truth


def test_metrics_equal_hand_computed(logged: tuple[Store, int, list[str]]) -> None:
    store, tid, _ = logged
    m = trial_metrics(store.load_log(tid))
    assert m["completed"] is True
    assert m["completion_time_s"] == 10.0
    assert m["collisions"] == 2
    assert m["score_s"] == pytest.approx(10.0 + 2 * 10.0)
    assert m["task_count"] == 1
    assert m["task_time_s"] == pytest.approx(4.0)  # prompt at 2 s, last card at 6 s
    assert m["task_errors"] == 1 and m["task_missed"] == 0
    assert m["pct_teleoperation"] == pytest.approx(60.0)
    assert m["pct_autonomy"] == pytest.approx(40.0)
    assert m["pct_stop"] == pytest.approx(0.0)
    assert m["loa_switches"] == 3
    assert m["loa_switches_operator"] == 2 and m["loa_switches_emics"] == 1
    # 4 s operator -> 7 s EMICS reverts it (3 s), 7 s EMICS -> 9 s operator reverts it (2 s)
    assert m["conflicts"] == 2
    assert m["conflicts_emics_reverts_operator"] == 1
    assert m["conflicts_operator_reverts_emics"] == 1
    assert m["tlx_raw"] == pytest.approx(155 / 6) and m["tlx_weighted"] is None
    narrow = trial_metrics(store.load_log(tid), MetricsConfig(conflict_window_s=2.5))
    assert narrow["conflicts"] == 1 and narrow["conflicts_operator_reverts_emics"] == 1


def test_study_metrics_table_and_tidy(logged: tuple[Store, int, list[str]]) -> None:
    store, tid, _ = logged
    rows = study_metrics(store, "m")
    assert len(rows) == 1 and rows[0]["trial_id"] == tid and rows[0]["condition"] == "MI"
    table = format_metrics_table(rows)
    assert "P1" in table and "30.0" in table and len(table.splitlines()) == 2
    tidy = tidy_rows(rows)
    by = {r["metric"]: r["value"] for r in tidy}
    assert by["score_s"] == 30.0 and by["completed"] == 1 and by["collisions"] == 2
    assert {r["participant"] for r in tidy} == {"P1"}


def test_conflict_needs_exact_revert_and_adjacency() -> None:
    ch = [{"t": 0.0, "initiator": "emics", "previous": "autonomy", "new": "teleoperation"},
          {"t": 1.0, "initiator": "operator", "previous": "teleoperation", "new": "stop"}]
    assert conflicts_for_control(ch)["conflicts"] == 0  # not back to autonomy
    ch2 = [ch[0], {"t": 6.0, "initiator": "operator", "previous": "teleoperation",
                   "new": "autonomy"}]
    assert conflicts_for_control(ch2)["conflicts"] == 0  # outside 5 s
    assert conflicts_for_control(ch2, window_s=6.0)["conflicts"] == 1


def test_loa_fractions_interval_rule() -> None:
    t = np.array([1.0, 2.0, 4.0])
    loa = np.array(["stop", "autonomy", "teleoperation"], dtype=object)
    fr = loa_time_fractions(t, loa)
    assert fr == {"stop": 25.0, "autonomy": 25.0, "teleoperation": 50.0, "shared": 0.0}
