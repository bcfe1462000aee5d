"""Replay and fit work for every switcher plugin: a trial's logged inputs through its own
switcher reproduce its switcher-made LOA changes."""

from __future__ import annotations

from pathlib import Path

import pytest

from ocu_server.experiment.batch import run_batch
from ocu_server.experiment.executor import SerialExecutor
from ocu_server.experiment.fit import fit_study, parse_grid
from ocu_server.experiment.replay import ReplayError, replay_inputs, replay_trial, run_switcher
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.switching.switchers import HierConfig


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay_sw") / "r.sqlite3"
    study = parse_study({
        "name": "rps", "arena": "usar_office", "design": "all_permutations",
        "conditions": [{"name": "CA", "mode": "mi", "switcher": "ca"},
                       {"name": "HIER", "mode": "mi", "switcher": "hier"},
                       {"name": "NEG", "mode": "mi", "switcher": "nemics"},
                       {"name": "HI", "mode": "hi", "switcher": "none"}],
        "training": None, "trial_time_limit_s": 45, "localisation": "truth"})
    run_batch(path, study, 1, seed=11, executor=SerialExecutor())
    return path


def _switcher_changes(log) -> list[float]:  # type: ignore[no-untyped-def]
    return [float(e["t"]) for e in log.events if e["type"] == "loa_changed" and "decision" in e]


def test_replay_reproduces_plugin_switches(db: Path) -> None:
    with Store(db) as store:
        seen = 0
        for tr in store.list_trials("rps"):
            if tr.condition == "HI":
                continue
            log = store.load_log(tr.id)
            res = replay_trial(store, tr.id)
            assert res.predicted_switch_times == _switcher_changes(log), tr.condition
            kinds = {d.kind for d in res.decisions}
            assert kinds == {tr.config["switcher"] if tr.config["switcher"] != "fuzzy"
                             else "emics"}  # type: ignore[index]
            seen += len(res.predicted_switch_times)
        assert seen >= 1


def test_hier_replay_needs_intent(db: Path) -> None:
    with Store(db) as store:
        tr = next(t for t in store.list_trials("rps") if t.condition == "HIER")
        log = store.load_log(tr.id)
        with pytest.raises(ReplayError, match="intent"):
            run_switcher(replay_inputs(log), HierConfig())
        inp = replay_inputs(log, intent=True)
        assert inp.intent_max is not None and inp.intent_max.max() > 0.0


def test_fit_runs_for_a_plugin_switcher(db: Path) -> None:
    with Store(db) as store:
        res = fit_study(store, "rps", parse_grid("alpha=0.04:0.08:0.02"), 3.0, 10.0,
                        switcher="hier")
    assert res.trials == 1 and len(res.cost) == 3


def test_negotiation_counts_in_the_metrics(db: Path) -> None:
    from ocu_server.experiment.metrics import NEGOTIATION_METRICS, trial_metrics

    with Store(db) as store:
        for tr in store.list_trials("rps"):
            log = store.load_log(tr.id)
            m = trial_metrics(log)
            if tr.condition != "NEG":
                assert all(m[k] is None for k in NEGOTIATION_METRICS), tr.condition
                continue
            neg = [e for e in log.events if e["type"] == "negotiation"]
            started = [e for e in neg if e["phase"] == "started"]
            assert m["proposals"] == sum(e["initiator"] == "emics" for e in started)
            assert m["operator_offers"] == sum(e["initiator"] == "operator" for e in started)
            ended = (m["proposals_accepted"] + m["proposals_refused"] + m["proposals_timed_out"]
                     + m["proposals_cancelled"])
            assert ended <= m["proposals"]  # one may still be open at the end
            assert m["proposals"] + m["operator_offers"] >= 1  # some negotiation was counted
            # the human model presses an LOA once and waits: one offer event per negotiation
            offers = [e for e in neg if e["phase"] == "offer" and e.get("by") == "operator"]
            assert len(offers) == m["operator_offers"]
