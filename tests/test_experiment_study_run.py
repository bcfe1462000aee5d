"""A full small study driven headless: training, baseline, 3 conditions in counterbalanced
order, tasks answered, TLX; the stored rows and the metrics from the log match the live trials."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ocu_server.experiment.export import export_study
from ocu_server.experiment.metrics import (
    analysis_records,
    format_metrics_table,
    study_metrics,
    trial_metrics,
)
from ocu_server.experiment.session import prepare_trial
from ocu_server.experiment.simulated import TaskAnsweringOperator, save_simulated_tlx
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import assign_order, parse_study
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event

STUDY: dict[str, Any] = {
    "name": "pilot", "arena": "training", "localisation": "truth", "design": "latin_square",
    "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                   {"name": "MI", "mode": "mi"}, {"name": "RI", "mode": "ri"}],
    "training": {"arena": "training", "mode": "hi", "time_limit_s": 120, "max_collisions": 5},
    "baseline": {"task": "mental_rotation", "position": "first"},
    "trial_time_limit_s": 120,
}


def test_full_study(tmp_path: Path) -> None:
    store = Store(tmp_path / "study.sqlite3")
    store.create_study(parse_study(STUDY))
    store.register_participant("pilot", "P00")
    part = store.register_participant("pilot", "P01")
    rng = np.random.default_rng(7)
    live: dict[int, dict[str, Any]] = {}
    ran: list[str] = []
    while (tr := store.next_trial("pilot", "P01")) is not None:
        run = prepare_trial(store, tr.id, simulated=True)
        kind = "idle" if tr.kind == "baseline" else "delegating"
        op = TaskAnsweringOperator(make_operator(kind, run.trial.arena, 3), run.trial.arena,
                                   rng, card_s=0.5, error_rate=0.2)
        events: list[Event] = list(run.trial.events)
        while not run.done:
            events = run.trial.step(op.act(run.trial.snapshot(), events))
            run.recorder.record(run.trial.snapshot(), events)
        done = run.recorder.finish("completed")
        live[tr.id] = run.trial.summary()
        save_simulated_tlx(store, done.id)
        ran.append(tr.condition)

    order = [STUDY["conditions"][i]["name"] for i in assign_order("latin_square", part.index, 3)]
    assert ran == ["training", "baseline", *order]
    assert order == ["MI", "RI", "HI"]
    trials = store.list_trials("pilot", "P01")
    assert [t.status for t in trials] == ["completed"] * 5
    assert trials[0].passed is True
    assert all(t.simulated and t.seed is not None and t.config for t in trials)
    assert [t.status for t in store.list_trials("pilot", "P00")] == ["planned"] * 5

    for t in trials:
        counts = store.counts(t.id)
        s = live[t.id]
        assert counts["questionnaires"] == (0 if t.kind == "baseline" else 1)
        assert counts["samples"] == pytest.approx(s["sim_time_s"] * 20, abs=1)  # every tick
        assert counts["task_items"] == 10 and counts["task_answers"] == 10
        assert counts["scans"] == pytest.approx(s["sim_time_s"] * 10, abs=1)  # laser rate
        scans = store.load_scans(t.id)
        assert all(len(sc.ranges) == 271 for sc in scans)  # 1081 beams, every 4th
        assert np.isfinite(scans[-1].ranges).any()
        log = store.load_log(t.id)
        assert np.all(np.diff(log.samples["t"]) <= 0.1 + 1e-9)  # >= 10 Hz, no gaps
        m = trial_metrics(log)
        assert m["collisions"] == s["collisions"]
        assert m["loa_switches"] == s["loa_switches"]["total"]
        assert m["loa_switches_emics"] == s["loa_switches"]["emics"]
        assert m["task_count"] == 1 and m["task_missed"] == 0
        assert m["task_time_s"] == pytest.approx(5.0, abs=0.06)  # 10 cards x 0.5 s
        answers = [a for a in log.task_answers]
        assert m["task_errors"] == sum(1 for a in answers if a["correct"] is False)
        assert (m["tlx_raw"] is None) == (t.kind == "baseline")  # modelled; none for the task alone
        total = s["sim_time_s"]
        for loa, secs in s["time_in_loa_s"].items():
            assert m[f"pct_{loa}"] == pytest.approx(100 * secs / total, abs=0.5)
        if t.kind != "baseline":
            assert m["completed"] and m["completion_time_s"] == pytest.approx(
                s["waypoint_times_s"][-1])
            assert m["score_s"] == pytest.approx(
                s["waypoint_times_s"][-1] + 10 * s["collisions"])

    rows = study_metrics(store, "pilot")
    recs = analysis_records(rows)
    assert {r["condition"] for r in recs} == {"baseline", "MI", "RI", "HI"}
    assert all(r["value"] is not None for r in recs)
    assert [r["condition"] for r in rows] == ["training", "baseline", "MI", "RI", "HI"]
    assert "P01" in format_metrics_table(rows)
    files = export_study(store, "pilot", tmp_path / "export")
    assert all(f.stat().st_size > 0 for f in files)
