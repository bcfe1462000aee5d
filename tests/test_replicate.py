"""``ocu-sim replicate``: published table beside the simulated one, directions checked."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from ocu_server.cli import main
from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.replicate import (
    PublishedStat,
    check_metric,
    resolve_study,
    shipped_studies,
)


def test_experiment1_ships_a_cited_published_table() -> None:
    assert "experiment1" in shipped_studies()
    definition, table, _, _ = resolve_study("experiment1")
    assert definition.name == table.study and table.participants == 16
    assert "Chiou" in table.source
    ct = table.metrics["completion_time_s"]
    assert (ct["HI"].mean, ct["HI"].sd, ct["MI"].mean, ct["RI"].mean) == (418.5, 34.9, 374.2,
                                                                          392.3)
    with pytest.raises(StudyError, match="unknown study"):
        resolve_study("experiment9")


def test_check_metric_directions_hold_or_not() -> None:
    pub = {"A": PublishedStat(mean=10.0), "B": PublishedStat(mean=5.0),
           "C": PublishedStat(mean=7.0)}
    recs = [{"participant": f"P{i}", "condition": c, "metric": "m", "value": v + 0.1 * i}
            for i in range(6) for c, v in (("A", 1.0), ("B", 3.0 + (i % 2)), ("C", 9.0))]
    mc = check_metric("m", pub, recs, ["A", "B", "C"])
    got = {(p.a, p.b): p.holds for p in mc.pairs}
    assert got == {("A", "B"): False, ("A", "C"): False, ("B", "C"): True}
    assert mc.anova is not None and mc.anova["p"] < 0.05
    assert mc.simulated["A"]["mean"] == pytest.approx(1.25)


STUDY = {"name": "mini", "arena": "training", "localisation": "truth", "design": "latin_square",
         "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                        {"name": "MI", "mode": "mi"}],
         "training": None, "trial_time_limit_s": 90}
PUBLISHED = {"study": "mini", "source": "A made-up paper (2024)", "participants": 2,
             "metrics": {"completion_time_s": {"HI": {"mean": 60.0, "sd": 5.0},
                                               "MI": {"mean": 50.0}},
                         "tlx_raw": {"HI": {"mean": 40.0}, "MI": {"mean": 30.0}}}}


def test_replicate_cli_writes_an_honest_report(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mini.yaml").write_text(yaml.safe_dump(STUDY))
    (tmp_path / "mini_published.yaml").write_text(yaml.safe_dump(PUBLISHED))
    out = tmp_path / "rep"
    # the waypoints operator (autonomy) keeps the test fast; the human model is tested elsewhere
    fast = ["--operator", "waypoints", "--no-progress"]
    rc = main(["replicate", str(tmp_path / "mini.yaml"), "--participants", "2", "--seed", "3",
               "--out", str(out), *fast])
    assert rc == 0
    text = capsys.readouterr().out
    assert "published directions hold" in text and "wall time" in text
    assert "MODELLED" in text  # the TLX is said to be modelled, not questionnaire data
    md = (out / "replication.md").read_text()
    data = json.loads((out / "replication.json").read_text())
    assert data["participants"] == 2 and data["trials"] == 4
    ct = next(m for m in data["metrics"] if m["metric"] == "completion_time_s")
    assert ct["published"]["HI"] == {"mean": 60.0, "sd": 5.0}
    assert ct["simulated"]["HI"]["n"] == 2 and ct["simulated"]["HI"]["mean"] > 0
    assert ct["pairs"][0]["published_dir"] == ">"
    assert "| HI | 60.0 (5.0) |" in md
    assert not list(tmp_path.glob("*.sqlite3"))  # a temporary database unless --db
    # a report without a run needs a database to read
    assert main(["replicate", str(tmp_path / "mini.yaml"), "--out", str(out), "--no-run"]) == 2


def test_tlx_note_says_modelled_or_missing() -> None:
    from ocu_server.experiment.metrics import tlx_note

    rows = [{"kind": "condition", "status": "completed", "simulated": True, "tlx_raw": None}]
    assert "missing for all trials" in tlx_note(rows)
    rows[0]["tlx_raw"] = 30.0
    assert "MODELLED" in tlx_note(rows)
    rows[0]["simulated"] = False
    assert "questionnaire answers" in tlx_note(rows)
