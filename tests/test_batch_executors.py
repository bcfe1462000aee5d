"""Batch executors: stored results identical with 1 process, 2 processes and Ray; a killed
worker's trial is retried; arenas travel with the tasks; progress output.

One local Ray cluster (2 CPUs, no dashboard) serves the whole test session."""

from __future__ import annotations

import argparse
import io
import os
import shutil
from collections.abc import Iterator
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import pytest
import ray
import yaml
from batch_rows import stored_rows

from ocu_server.arena import loader
from ocu_server.experiment.analysis_cli import add_analysis_commands
from ocu_server.experiment.batch import (
    CRASH_HOOK_ENV,
    BatchProgress,
    ParticipantResult,
    run_batch,
)
from ocu_server.experiment.cli import StudyCliError
from ocu_server.experiment.executor import ProcessExecutor, SerialExecutor, make_executor
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study

ARENA = "driver_only_arena"


def _study(name: str) -> dict[str, Any]:
    return {"name": name, "arena": ARENA, "design": "latin_square", "seed": 5,
            "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                           {"name": "MI", "mode": "mi", "switcher": "fuzzy"}],
            "training": None, "trial_time_limit_s": 12, "localisation": "truth"}


@pytest.fixture(scope="session")
def driver_arenas(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """An arena folder only this (driver) process knows: its search path is patched here, so
    spawned or Ray workers, which import ocu_server afresh, cannot resolve ``ARENA``."""
    root = tmp_path_factory.mktemp("driver_arenas")
    dst = root / ARENA
    shutil.copytree(loader.shipped_arenas_dir() / "training", dst)
    scn = dst / "scenario.yaml"
    scn.write_text(scn.read_text().replace("name: training", f"name: {ARENA}", 1))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(loader, "arena_search_dirs", lambda: [root, loader.shipped_arenas_dir()])
        mp.delenv(loader.ENV_VAR, raising=False)
        yield root


@pytest.fixture(scope="session")
def ray_marker(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ray_crash") / "crashed"


@pytest.fixture(scope="session")
def ray_cluster(ray_marker: Path) -> Iterator[None]:
    """One local cluster per session. The crash hook is in the environment the workers
    inherit; it only matches the trial of the study ``crashy_ray``."""
    old = os.environ.get(CRASH_HOOK_ENV)
    os.environ[CRASH_HOOK_ENV] = f"crashy_ray/SIM02/0={ray_marker}"
    try:
        ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR",
                 log_to_driver=False)
    finally:
        if old is None:
            os.environ.pop(CRASH_HOOK_ENV, None)
        else:
            os.environ[CRASH_HOOK_ENV] = old
    yield
    ray.shutdown()


@pytest.fixture(scope="session")
def serial_rows(driver_arenas: Path, tmp_path_factory: pytest.TempPathFactory
                ) -> dict[str, Any]:
    db = tmp_path_factory.mktemp("serial") / "s.sqlite3"
    res = run_batch(db, parse_study(_study("ref")), 2, executor=SerialExecutor())
    assert res.trials == 4
    rows = stored_rows(db)
    assert len(rows["samples"]) > 400 and rows["questionnaires"]
    return rows


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ocu-sim")
    add_analysis_commands(p.add_subparsers(dest="command", required=True))
    return p


def test_two_processes_store_the_same_rows(serial_rows: dict[str, Any],
                                           tmp_path: Path) -> None:
    db = tmp_path / "p2.sqlite3"
    with ProcessExecutor(2) as ex:
        res = run_batch(db, parse_study(_study("p2")), 2, executor=ex)
    assert res.trials == 4 and ex.restarts == 0
    assert stored_rows(db) == serial_rows


def test_ray_cli_batch_stores_the_same_rows(serial_rows: dict[str, Any], ray_cluster: None,
                                            tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "study.yaml"
    spec.write_text(yaml.safe_dump(_study("viaray")))
    db = tmp_path / "ray.sqlite3"
    args = _parser().parse_args(["batch", "--study", str(spec), "--participants", "2",
                                 "--executor", "ray", "--db", str(db)])
    assert args.func(args) == 0
    assert stored_rows(db) == serial_rows
    err = capsys.readouterr().err  # not a terminal: one line per finished participant
    assert "batch: SIM01 done (2 trials" in err and "batch: SIM02 done" in err
    assert "\r" not in err
    assert ray.is_initialized()  # the session's cluster is used, not shut down


def test_killed_process_worker_trial_is_retried(serial_rows: dict[str, Any], tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    marker = tmp_path / "crashed"
    monkeypatch.setenv(CRASH_HOOK_ENV, f"crashy/SIM01/1={marker}")
    db = tmp_path / "crash.sqlite3"
    with ProcessExecutor(2) as ex:
        res = run_batch(db, parse_study(_study("crashy")), 2, executor=ex)
    assert marker.exists(), "the hook did not kill a worker"
    assert ex.restarts >= 1
    assert res.trials == 4
    with Store(db) as store:
        assert [t.status for t in store.list_trials("crashy")] == ["completed"] * 4
    assert stored_rows(db) == serial_rows  # the retry ran the same trial, same seed


def test_killed_ray_worker_trial_is_retried(serial_rows: dict[str, Any], ray_cluster: None,
                                            ray_marker: Path, tmp_path: Path) -> None:
    db = tmp_path / "crash_ray.sqlite3"
    with make_executor("ray") as ex:
        res = run_batch(db, parse_study(_study("crashy_ray")), 2, executor=ex)
    assert ray_marker.exists(), "the hook did not kill a Ray worker"
    assert res.trials == 4
    assert stored_rows(db) == serial_rows


def _die_once(marker: str) -> int:
    if not os.path.exists(marker):
        Path(marker).write_text("x")
        os._exit(5)
    return 7


def _always_die(_: int) -> int:
    os._exit(5)


def test_process_executor_retries_lost_tasks_then_gives_up(tmp_path: Path) -> None:
    with ProcessExecutor(2, max_retries=2) as ex:
        assert ex.submit(_die_once, str(tmp_path / "m")).result() == 7
        assert ex.restarts == 1
        with pytest.raises(BrokenProcessPool):
            ex.submit(_always_die, 0).result()
        assert ex.restarts == 3  # 1 + after the first attempt and the first retry
        assert list(ex.map(abs, [-1, -2])) == [1, 2]  # a fresh pool replaces the broken one
        assert ex.restarts == 4


def test_executor_choice_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="--address is for --executor ray"):
        make_executor("process", 2, "localhost:6379")
    with pytest.raises(ValueError, match="unknown executor"):
        make_executor("dask")
    spec = tmp_path / "s.yaml"
    spec.write_text(yaml.safe_dump(_study("x")))
    args = _parser().parse_args(["batch", "--study", str(spec), "--participants", "1",
                                 "--address", "h:1", "--db", str(tmp_path / "x.sqlite3")])
    with pytest.raises(StudyCliError, match="--address"):
        args.func(args)
    assert not (tmp_path / "x.sqlite3").exists()


def test_progress_bar_on_a_terminal_and_lines_otherwise() -> None:
    res = ParticipantResult("SIM01", [1, 2], 80.0, 3.5)
    plain = io.StringIO()
    p = BatchProgress(0, 2, "b", stream=plain)
    p.set_total(4)
    p.trial_done()
    p.trial_done()
    p.participant_done(res)
    p.close()
    line = plain.getvalue()
    assert line.startswith("b: SIM01 done (2 trials, 80 s simulated, 3.5 s CPU); "
                           "1/2 participants, 2/4 trials, ") and line.endswith(" s\n")
    assert line.count("\n") == 1 and "\r" not in line
    term = io.StringIO()
    t = BatchProgress(4, 2, "b", stream=term, tty=True)
    t.trial_done()
    t.add_trials(1)
    t.participant_done(res)
    t.close()
    out = term.getvalue()
    assert "\r" in out and "1/5" in out and "1/2 participants" in out
    assert "SIM01 done" not in out


def test_a_running_trial_of_another_host_is_never_marked_incomplete(tmp_path: Path) -> None:
    db = tmp_path / "shared.sqlite3"
    with Store(db) as store:
        store.create_study(parse_study({**_study("hosts"), "arena": "training"}))
        p = store.register_participant("hosts", "P1")
        tid = store.list_trials("hosts", p.code)[0].id
        store.start_trial(tid, seed=1)
        # owned by a process on another machine, silent for an hour (e.g. a paused trial)
        store.conn.execute("UPDATE trials SET owner = '4242@elsewhere#abc', heartbeat_at = 1.0 "
                           "WHERE id = ?", (tid,))
    with Store(db) as store:
        assert store.recovered == [] and store.foreign_running == [tid]
        assert store.get_trial(tid).status == "running"
        nxt = store.list_trials("hosts", p.code)[1].id
        with pytest.raises(Exception, match=f"another host.*ocu-sim study recover {tid}"):
            store.start_trial(nxt, seed=2, force=True)
    from ocu_server.experiment.cli import add_study_commands

    parser = argparse.ArgumentParser(prog="ocu-sim")
    add_study_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["study", "recover", str(tid), "--db", str(db)])
    assert args.func(args) == 0
    with Store(db) as store:
        assert store.get_trial(tid).status == "incomplete" and store.foreign_running == []
    with pytest.raises(StudyCliError, match="not running"):
        args.func(args)


def test_fit_grid_on_ray_equals_serial(ray_cluster: None) -> None:
    import numpy as np

    from ocu_server.experiment.fit import FitTrial, evaluate_grid
    from ocu_server.experiment.replay import ReplayInputs
    from ocu_server.switching import EmicsConfig

    rng = np.random.default_rng(2)
    n = 2000
    cmd = 0.3 - np.repeat(rng.uniform(0.0, 0.15, 40), n // 40)[:n]
    inp = ReplayInputs(np.arange(n) / 20.0, np.full(n, 0.3), cmd, np.ones(n, bool), 20.0, 10.0)
    trials = [FitTrial("a", inp, EmicsConfig(), (10.0, 40.0)),
              FitTrial("b", inp, EmicsConfig(), (25.0,))]
    grid = {"alpha": [0.04, 0.06, 0.08], "lockout_s": [5.0, 10.0]}
    with make_executor("ray") as ex:
        on_ray = evaluate_grid(trials, grid, 3.0, 5.0, ex)
    np.testing.assert_array_equal(on_ray, evaluate_grid(trials, grid, 3.0, 5.0))
