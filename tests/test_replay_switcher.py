"""Replay: a trial's logged inputs through its own switcher reproduce its switch times."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ocu_server.experiment.batch import run_batch
from ocu_server.experiment.executor import SerialExecutor
from ocu_server.experiment.replay import (
    ReplayError,
    logged_switch_times,
    replay_inputs,
    replay_trial,
    run_switcher,
)
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.switching import EmicsConfig, ThresholdConfig


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "r.sqlite3"
    study = parse_study({
        "name": "rp", "arena": "training", "design": "all_permutations",
        "conditions": [{"name": "MI", "mode": "mi", "switcher": "fuzzy"},
                       {"name": "MIt", "mode": "mi", "switcher": "threshold"}],
        "training": None, "trial_time_limit_s": 40, "localisation": "truth"})
    run_batch(path, study, 2, seed=3, executor=SerialExecutor())
    return path


def test_replay_reproduces_logged_switch_times_exactly(db: Path) -> None:
    with Store(db) as store:
        trials = store.list_trials("rp")
        n_switches = 0
        for tr in trials:
            log = store.load_log(tr.id)
            logged = logged_switch_times(log, "emics")
            res = replay_trial(store, tr.id)
            assert res.predicted_switch_times == logged, tr.condition
            n_switches += len(logged)
            assert len(res.decisions) == len(log.samples["tick"]) // 4 + (
                1 if len(log.samples["tick"]) % 4 else 0)
        assert n_switches >= 1  # at least one trial had switcher switches to reproduce


def test_replay_other_configuration_and_inputs(db: Path) -> None:
    with Store(db) as store:
        tr = store.list_trials("rp")[0]
        log = store.load_log(tr.id)
        inp = replay_inputs(log)
        # tick 0 sees no previous command; cmd at tick k is the logged command of row k
        assert inp.cmd_v[0] == 0.0
        np.testing.assert_array_equal(inp.cmd_v[1:], log.samples["cmd_v"][:-1])
        assert np.all(np.isfinite(inp.expert_v))
        # a huge threshold never switches; a lockout-free tiny one switches whenever E > thr
        assert run_switcher(inp, ThresholdConfig(threshold=10.0)).predicted_switch_times == []
        res = run_switcher(inp, ThresholdConfig(threshold=1e-6, lockout_s=0.0, warmup_ticks=0))
        assert len(res.predicted_switch_times) == sum(d.switch for d in res.decisions)
        sw = replay_trial(store, tr.id, EmicsConfig(lockout_s=0.0))
        assert all(not d.locked for d in sw.decisions)


def test_replay_refuses_logs_with_gaps(db: Path) -> None:
    with Store(db) as store:
        log = store.load_log(store.list_trials("rp")[0].id)
        log.samples = {k: v[::2] for k, v in log.samples.items()}
        with pytest.raises(ReplayError, match="one per simulation tick"):
            replay_inputs(log)
