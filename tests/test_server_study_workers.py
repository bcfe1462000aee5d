"""Study trials in worker processes (``--workers``): the experimenter's ``start`` runs the trial
on a worker (placed by load), the worker records, the front writes the study database.

Real servers on free loopback ports, real WebSocket clients:
- the stored rows of a study (a baseline and a condition trial) are identical in-process and
  on a worker (same seed, no operator commands: the command log is empty in both);
- the worker -> front pipe is bounded: with the front not reading, droppable frames are
  dropped and counted while the recorder's rows are held (none lost: still identical rows);
  rows held too long fail the trial loudly (``incomplete`` with the reason, rows kept);
- SIGKILL of the trial's worker mid-trial: the trial is ``incomplete`` naming the worker, what
  was recorded stays, its clients get ``session_failed``, a session on the other worker goes
  on, the server serves and the retried trial runs.
"""

from __future__ import annotations

import asyncio
import os
import signal
import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from server_fixture import LiveServer, run, test_settings
from test_experiment_server import TOKEN as EXP_TOKEN
from test_experiment_server import test_abort_and_retry as test_worker_mode_abort_and_retry
from test_experiment_server import (
    test_full_study_through_the_server as test_worker_mode_full_study,
)

from ocu_server.api.pipe import PipeLimits
from ocu_server.api.protocol import ErrorMessage, StateMessage, TaskPromptMessage
from ocu_server.client import OcuClient

__all__ = ["test_worker_mode_abort_and_retry", "test_worker_mode_full_study"]

TOKEN = "test-token-studyworkers"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


def _study(name: str, limit_s: float = 8.0) -> dict[str, Any]:
    """A short study on the training arena: a baseline (a task at t = 0) and one HI trial;
    AMCL localisation (seeded noise in every sample). Same seed whatever the name."""
    return {"name": name, "arena": "training", "training": None,
            "baseline": {"task": "mental_rotation", "position": "first"},
            "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"}],
            "trial_time_limit_s": limit_s}


def _server(tmp: Path, workers: int) -> LiveServer:
    # watchdog_s: a real-time hold (a late tick on the loaded machine) would change the trial;
    # this test is about where it runs, so no holds.
    return LiveServer(test_settings(db=tmp / "study.sqlite3", experimenter_token=TOKEN,
                                    default_session=None, time_scale=4.0, camera=False,
                                    workers=workers, watchdog_s=60.0, max_catchup_s=60.0))


@pytest.fixture(scope="module")
def inproc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = _server(tmp_path_factory.mktemp("inproc"), 0)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def workers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = _server(tmp_path_factory.mktemp("workers"), 2)
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def _wait_samples(server: LiveServer, tid: int, n: int, timeout_s: float = 30.0) -> None:
    """Until the trial's stored samples reach ``n`` (wall-clock timeout)."""
    deadline = time.monotonic() + timeout_s
    while len(_rows(server.settings.db, tid)["samples"]) < n:
        assert time.monotonic() < deadline, f"fewer than {n} samples of trial {tid} stored"
        time.sleep(0.1)


def _http(server: LiveServer) -> httpx.Client:
    return httpx.Client(base_url=server.url, timeout=30.0, headers=AUTH)


def _start(h: httpx.Client, study: str, code: str) -> tuple[int, str]:
    r = h.post(f"/api/experiment/studies/{study}/participants/{code}/start")
    assert r.status_code == 201, r.text
    started = r.json()
    return int(started["trial"]["id"]), str(started["session"])


def _wait_status(h: httpx.Client, tid: int, timeout: float = 90.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while True:
        tr: dict[str, Any] = h.get(f"/api/experiment/trials/{tid}").json()
        if tr["status"] != "running":
            return tr
        assert time.monotonic() < deadline, tr
        time.sleep(0.1)


TABLES = {"samples": "tick", "events": "seq", "scans": "tick", "plans": "tick",
          "task_items": "prompt_id, item_index", "task_answers": "prompt_id, item_index, t"}


def _rows(db: Path, tid: int) -> dict[str, list[tuple[Any, ...]]]:
    """Every stored row of a trial (without the trial id), per table, in order."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        out = {}
        for table, order in TABLES.items():
            cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})")
                    if r[1] not in ("trial_id", "id")]
            out[table] = con.execute(f"SELECT {', '.join(cols)} FROM {table} "
                                     f"WHERE trial_id = ? ORDER BY {order}", (tid,)).fetchall()
        return out
    finally:
        con.close()


def _run_participant(server: LiveServer, study: dict[str, Any], code: str,
                     during: Any = None) -> list[int]:
    """Register ``code`` and run their trials to the end (no operator commands: an observer
    watches); ``during(server, session)`` runs while each trial runs. The trial ids."""
    ids = []
    with _http(server) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        r = h.post(f"/api/experiment/studies/{study['name']}/participants", json={"code": code})
        assert r.status_code == 201, r.text
        for _ in r.json()["trials"]:
            tid, sid = _start(h, study["name"], code)

            async def watch(sid: str = sid, tid: int = tid) -> None:
                async with await OcuClient.connect(server.url, sid, role="observer") as c:
                    assert c.hello.session == sid
                    if during is not None:
                        await asyncio.to_thread(during, server, sid)
                    m = await c.wait_for(lambda m: isinstance(m, TaskPromptMessage)
                                         and m.prompt.get("kind") == "tlx", 120.0)
                    assert isinstance(m, TaskPromptMessage) and m.prompt["trial_id"] == tid

            run(watch(), timeout=150.0)
            tr = _wait_status(h, tid)
            assert tr["status"] == "completed", tr
            ids.append(tid)
    return ids


def _worker_of(server: LiveServer, sid: str) -> dict[str, Any]:
    with server.http() as h:
        w: dict[str, Any] = h.get(f"/api/sessions/{sid}").json()["worker"]
        return w


def test_a_study_trial_runs_on_a_worker_and_records_the_same_rows(
        inproc: LiveServer, workers: LiveServer) -> None:
    seen: list[dict[str, Any]] = []
    ref = _run_participant(inproc, _study("same"), "P01")
    ids = _run_participant(workers, _study("same"), "P01",
                           during=lambda s, sid: seen.append(_worker_of(s, sid)))
    assert len(seen) == 2 and all(w is not None and w["pid"] != os.getpid() for w in seen)
    assert ref == ids
    for tid in ids:
        a, b = _rows(inproc.settings.db, tid), _rows(workers.settings.db, tid)
        assert a["samples"] and a["scans"] and a["events"]
        for table in TABLES:
            assert a[table] == b[table], table
    assert _rows(inproc.settings.db, ids[0])["task_items"]  # the baseline's cards


def _set_limits(server: LiveServer, limits: PipeLimits) -> None:
    async def apply() -> None:
        pool = server.app.state.manager.pool
        for w in pool.workers:
            w.channel.send(("limits", limits))

    server.call(apply())


SNDBUF = 32 << 10  # the worker's socket buffer in these tests (the OS's may be much larger)


def _pause_front(server: LiveServer, sid: str, seconds: float) -> None:
    """The front stops reading the worker of ``sid`` for ``seconds`` (it cannot keep up)."""
    async def pause(on: bool) -> None:
        ch = server.app.state.manager.sessions[sid].worker.channel
        if on:
            ch.pause_reading()
        else:
            ch.resume_reading()

    server.call(pause(True))
    time.sleep(seconds)
    server.call(pause(False))


def test_a_front_that_does_not_keep_up_drops_states_never_rows(
        inproc: LiveServer, workers: LiveServer) -> None:
    """Pipe bound 32 KiB: while the front reads nothing for 3 s, droppable frames are dropped
    (counted), the buffer stays bounded, the recorder's rows are held and all arrive: the
    stored rows equal the in-process run's (the same study, seed and empty command log)."""
    _set_limits(workers, PipeLimits(high=32 << 10, low=8 << 10, hold_s=60.0, sndbuf=SNDBUF))
    dropped: list[int] = []

    def during(server: LiveServer, sid: str) -> None:
        time.sleep(0.5)
        _pause_front(server, sid, 3.0)
        time.sleep(1.5)  # a load report after the pause
        with server.http() as h:
            dropped.append(h.get(f"/api/sessions/{sid}").json()["pipe_dropped_states"])

    study = dict(_study("slowfront", limit_s=24.0), baseline=None)
    try:
        ids = _run_participant(workers, study, "P01", during=during)
        peaks = [w.pipe_peak for w in workers.app.state.manager.pool.workers]
    finally:
        _set_limits(workers, PipeLimits())
    print(f"front paused 3 s: states dropped in the worker {dropped}, pipe peak {peaks} bytes")
    assert all(d > 0 for d in dropped), dropped
    assert max(peaks) < 512 << 10, peaks  # unbounded it grows with every frame
    ref = _run_participant(inproc, study, "P01")
    assert ref == ids
    for tid in ids:
        a, b = _rows(inproc.settings.db, tid), _rows(workers.settings.db, tid)
        for table in TABLES:
            assert a[table] == b[table], table


def test_rows_held_too_long_fail_the_trial_loudly(workers: LiveServer) -> None:
    """hold_s 1 s and a front that reads nothing for 3 s: the trial fails (``incomplete``,
    the reason says why), its clients are told, the rows recorded so far are all stored."""
    study = dict(_study("heldrows", limit_s=60.0), baseline=None)
    with _http(workers) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        h.post("/api/experiment/studies/heldrows/participants", json={"code": "P01"})
        _set_limits(workers, PipeLimits(high=32 << 10, low=8 << 10, hold_s=1.0,
                                        sndbuf=SNDBUF))
        try:
            tid, sid = _start(h, "heldrows", "P01")

            async def scenario() -> None:
                async with await OcuClient.connect(workers.url, sid, role="observer") as c:
                    await c.next_state()
                    await asyncio.to_thread(_pause_front, workers, sid, 3.0)
                    err = await c.wait_for(lambda m: isinstance(m, ErrorMessage)
                                           and m.code == "session_failed", 30.0)
                    assert isinstance(err, ErrorMessage) and "recorded rows" in err.message

            run(scenario(), timeout=60.0)
        finally:
            _set_limits(workers, PipeLimits())
        tr = _wait_status(h, tid)
    assert tr["status"] == "incomplete" and "recorded rows" in tr["end_reason"], tr
    rows = _rows(workers.settings.db, tid)
    ticks = [r[0] for r in rows["samples"]]
    assert ticks == list(range(1, len(ticks) + 1)) and len(ticks) > 20  # no holes, none lost


def test_sigkill_of_the_trial_worker_marks_it_incomplete_and_the_server_serves(
        workers: LiveServer) -> None:
    study = dict(_study("killed", limit_s=120.0), baseline=None)
    with _http(workers) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        h.post("/api/experiment/studies/killed/participants", json={"code": "P01"})
        tid, sid = _start(h, "killed", "P01")
        victim = _worker_of(workers, sid)
        others = []
        for seed in range(6):  # a free session on the other worker (placed by load)
            other = workers.create_session(arena="training", mode="teleop", seed=seed)
            others.append(other)
            if _worker_of(workers, other)["index"] != victim["index"]:
                break
        assert _worker_of(workers, others[-1])["index"] != victim["index"]
        db = workers.settings.db
        deadline = time.monotonic() + 30.0
        while len(_rows(db, tid)["samples"]) < 40:  # some rows are written
            assert time.monotonic() < deadline
            time.sleep(0.2)

        async def scenario() -> None:
            dead = await OcuClient.connect(workers.url, sid, role="observer")
            alive = await OcuClient.connect(workers.url, others[-1])
            await dead.next_state()
            last = (await dead.next_state()).seq
            os.kill(victim["pid"], signal.SIGKILL)
            err = await dead.wait_for(lambda m: isinstance(m, ErrorMessage)
                                      and m.code == "session_failed", 20.0)
            assert isinstance(err, ErrorMessage) and "died" in err.message
            assert await dead.wait_closed(10.0) == 1011
            assert last > 0
            seq0 = (await alive.next_state()).seq
            for _ in range(10):
                s = await alive.next_state()
            assert isinstance(s, StateMessage) and s.seq > seq0
            await alive.close()

        run(scenario(), timeout=90.0)
        tr = _wait_status(h, tid)
        assert tr["status"] == "incomplete", tr
        assert f"worker process {victim['index']} (pid {victim['pid']}) died" in \
            tr["end_reason"], tr
        ticks = [r[0] for r in _rows(db, tid)["samples"]]
        assert len(ticks) >= 40 and ticks == list(range(1, len(ticks) + 1))
        st = h.get("/api/experiment/studies/killed").json()
        assert st["live"] == {}
        # the server serves: the trial is retried and runs on a live worker
        assert h.post(f"/api/experiment/trials/{tid}/retry").status_code == 201
        tid2, sid2 = _start(h, "killed", "P01")
        assert _worker_of(workers, sid2)["pid"] != victim["pid"]
        assert h.post(f"/api/experiment/trials/{tid2}/mark",
                      json={"label": "note", "note": "after the kill"}).status_code == 204
        r = h.post(f"/api/experiment/trials/{tid2}/abort", json={"reason": "test over"})
        assert r.status_code == 200 and r.json()["status"] == "aborted", r.text
        labels = [e[3] for e in _rows(db, tid2)["events"] if e[2] == "mark"]
        assert len(labels) == 3 and "after the kill" in labels[1]
    for other in others:
        workers.delete_session(other)


# ``test_experiment_server``'s full study (training, the conditions in the assigned order,
# marks, triggers, the secondary task, the TLX prompt to a late joiner; abort and retry) runs
# here again against a worker-mode server: the same protocol for operators and experimenters.
@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    """``test_experiment_server``'s server, with its sessions in two worker processes."""
    db = tmp_path_factory.mktemp("exp-workers") / "study.sqlite3"
    srv = LiveServer(test_settings(db=db, experimenter_token=EXP_TOKEN, default_session=None,
                                   time_scale=10.0, camera=False, workers=2))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def test_the_front_view_of_a_study_session_has_its_trials_placements(
        workers: LiveServer) -> None:
    """The camera view (in the front) shows the victims and hazards the worker's Trial drew,
    not the arena file's."""
    from ocu_server.arena import load_arena
    from ocu_server.experiment.store import Store
    from ocu_server.tasks.floor_plan import placements_of

    study = dict(_study("placed", limit_s=60.0), baseline=None, arena="usar_office")
    with _http(workers) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        h.post("/api/experiment/studies/placed/participants", json={"code": "P01"})
        tid, sid = _start(h, "placed", "P01")
        session = workers.app.state.manager.sessions[sid]
        store = Store(workers.settings.db, recover=False)
        try:
            stored = store.get_trial(tid).placements
        finally:
            store.close()
        assert stored and stored["victims"] and placements_of(session.arena) == stored
        assert stored != placements_of(load_arena("usar_office"))  # drawn from the seed
        assert h.post(f"/api/experiment/trials/{tid}/abort").status_code == 200


def test_the_pipe_bound_congests_and_overflows_once() -> None:
    """A worker's pipe end whose reader stops: past ``high`` it is congested (senders drop
    droppable frames, hold rows), past ``hard`` ``on_overflow`` runs once; read again, it
    drains and every message arrives, in order."""
    import socket

    from ocu_server.api.pipe import Channel

    async def scenario() -> None:
        a, b = socket.socketpair()
        got: list[Any] = []
        overflows: list[int] = []
        loop = asyncio.get_running_loop()
        limits = PipeLimits(high=4 << 10, low=1 << 10, hard=256 << 10, hold_s=1.0)

        def channel(sock: socket.socket, on_batch: Any, **kw: Any) -> Any:
            ch = Channel(on_batch, lambda: None, **kw)
            return loop.connect_accepted_socket(lambda: ch, sock=sock), ch

        wa, worker = channel(a, lambda batch: None, limits=limits,
                             on_overflow=overflows.append)
        fa, front = channel(b, got.extend)
        await wa
        await fa
        front.pause_reading()
        blob = b"x" * 8192
        for i in range(200):  # 1.6 MB the front does not read
            worker.send(("rows", i, blob))
            await asyncio.sleep(0)
        assert worker.congested and len(overflows) == 1 and overflows[0] > limits.hard
        front.resume_reading()
        for _ in range(500):
            if len(got) == 200 and not worker.congested:
                break
            await asyncio.sleep(0.01)
        assert [m[1] for m in got] == list(range(200)) and not worker.congested
        worker.close()
        front.close()

    run(scenario(), timeout=30.0)


def test_an_overflowing_worker_fails_its_sessions_and_says_why() -> None:
    """``Worker.overflow`` (past ``PipeLimits.hard``): each session fails as one whose ticks
    fail; the front is told (``failed`` with the reason) through the same pipe."""
    import socket

    from ocu_server.api.pipe import Channel
    from ocu_server.api.settings import ServerSettings
    from ocu_server.api.worker_engine import Worker

    async def scenario() -> None:
        a, b = socket.socketpair()
        got: list[Any] = []
        loop = asyncio.get_running_loop()
        w = Worker(0, ServerSettings(camera=False, log_level="warning"))
        w.channel = Channel(w._on_batch, lambda: None, PipeLimits(), w.overflow)
        front = Channel(got.extend, lambda: None)
        await loop.connect_accepted_socket(lambda: w.channel, sock=a)
        await loop.connect_accepted_socket(lambda: front, sock=b)
        front.send(("create", 1, "s1", "training", "teleop", "none", 0, 0.0))
        for _ in range(600):
            if any(m[0] == "rpc" for m in got):
                break
            await asyncio.sleep(0.05)
        assert ("rpc", 1, True, None) in got
        w.overflow(99 << 20)
        for _ in range(100):
            if any(m[0] == "failed" for m in got):
                break
            await asyncio.sleep(0.02)
        (failed,) = [m for m in got if m[0] == "failed"]
        assert failed[1] == "s1" and "not reading" in failed[2]
        assert w.sessions["s1"].closed and w.sessions["s1"].failed == failed[2]
        await w._stop("s1")
        w.channel.close()
        front.close()

    run(scenario(), timeout=60.0)


def test_an_in_process_study_session_that_fails_leaves_its_trial_incomplete(
        inproc: LiveServer) -> None:
    """In-process too: a failing recorder fails the session, the trial is stored
    ``incomplete`` with the reason and what was recorded stays."""
    study = dict(_study("failing", limit_s=120.0), baseline=None)
    with _http(inproc) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        h.post("/api/experiment/studies/failing/participants", json={"code": "P01"})
        tid, _ = _start(h, "failing", "P01")
        _wait_samples(inproc, tid, 20)

        async def break_recorder() -> None:
            lt = inproc.app.state.experiment.live[tid]

            def broken(*_a: Any, **_k: Any) -> bool:
                raise OSError("disk full")

            lt.run.recorder.record = broken

        inproc.call(break_recorder())
        tr = _wait_status(h, tid)
    assert tr["status"] == "incomplete" and "disk full" in tr["end_reason"], tr
    ticks = [r[0] for r in _rows(inproc.settings.db, tid)["samples"]]
    assert len(ticks) >= 20 and ticks == list(range(1, len(ticks) + 1))


def test_a_server_shut_down_mid_trial_aborts_the_worker_trial_with_its_rows(
        tmp_path: Path) -> None:
    """Shutdown (as Ctrl-C) with a study trial running on a worker: the worker ends the
    recording (its last rows, the ``trial_end`` mark) and the front stores the trial
    ``aborted`` ("the live session was closed"), as in-process, before the database closes."""
    srv = LiveServer(test_settings(db=tmp_path / "s.sqlite3", experimenter_token=TOKEN,
                                   default_session=None, time_scale=4.0, camera=False,
                                   workers=1))
    srv.start()
    try:
        study = dict(_study("shutdown", limit_s=120.0), baseline=None)
        with _http(srv) as h:
            assert h.post("/api/experiment/studies", json=study).status_code == 201
            h.post("/api/experiment/studies/shutdown/participants", json={"code": "P01"})
            tid, _ = _start(h, "shutdown", "P01")
            _wait_samples(srv, tid, 20)
    finally:
        srv.stop()
    from ocu_server.experiment.store import Store

    store = Store(srv.settings.db, recover=False)
    try:
        tr = store.get_trial(tid)
        assert tr.status == "aborted" and tr.end_reason == "the live session was closed", tr
        log = store.load_log(tid)
        assert [e.get("label") for e in log.events if e["type"] == "mark"] == \
            ["trial_start", "trial_end"]
        t = log.samples["t"]
        assert tr.sim_time_s is not None and t[-1] == pytest.approx(tr.sim_time_s)
    finally:
        store.close()
