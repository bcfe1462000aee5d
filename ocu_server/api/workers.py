"""Live sessions on all cores: a pool of worker processes running the sessions' engines, and the
front process's view of a session that runs in one (:class:`RemoteSession`).

The front keeps what is about sockets: REST, the WebSocket connections and their outboxes
(:class:`ClientConn`), origin/size/rate checks and parsing of client messages. Each parsed
message goes to the session's worker with the front's receive time (``time.monotonic()``); the
worker's engine (today's ``Session``, see ``worker_engine``) applies it, ticks, and sends the
frames back as final JSON text, which the front queues on the sockets as-is.

Workers are spawned (``multiprocessing`` spawn context: a threaded, asyncio server is never
forked), ``ServerSettings.workers`` of them (``--workers N|auto``). A new session goes to the
live worker with the lowest load: the sum of its sessions' median tick work (reported every
second), a session not yet measured counted as the pool's median. A worker that dies takes only
its sessions: they fail like a session whose ticks fail (clients get ``session_failed`` and
close 1011, ``fail_listeners`` run: the default session is recreated on a live worker) and a
replacement worker is started.

Study trials run in workers too (:meth:`WorkerPool.create_study`, ``worker_study``): the
worker records, the front writes the rows it sends to the study database through the trial's
:class:`StudyLink` (the experimenter's), which also ends the trial in the store, or marks it
``incomplete`` with the reason when its session fails or its worker dies.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import logging
import multiprocessing as mp
import time
import uuid
from collections.abc import Callable
from multiprocessing.process import BaseProcess
from typing import Any, Protocol

from ocu_server.api import pipe
from ocu_server.api.pipe import Channel, Msg
from ocu_server.api.protocol import ClientMessage, ErrorMessage
from ocu_server.api.session import ClientConn, announce_closed, announce_failed, session_info
from ocu_server.api.settings import ServerSettings
from ocu_server.api.worker_engine import worker_main
from ocu_server.geometry import Pose2D

log = logging.getLogger("ocu_server.api")

WORKER_START_S = 120.0  # a worker not ready by then is given up (imports, numba cache)


class WorkerGoneError(LookupError):
    """The worker of a session died (or the session is gone from it)."""


class StudyLink(Protocol):
    """The front's end of a study trial running in a worker (``api.experimenter``): called on
    the event loop, in the order the worker sent."""

    def on_rows(self, rows: Any) -> None:
        """A recorder flush (``LogRows``): write it to the study database."""

    def on_end(self, status: str, reason: str, sim_time_s: float) -> None:
        """The recording ended (every row sent): end the trial in the store."""

    def on_failed(self, reason: str) -> None:
        """Its session failed or its worker died: the trial is ``incomplete``."""


def _rpc_error(value: Any) -> Exception:
    """An RPC's error answer as an exception (a StudyError travels as a tuple: it does not
    pickle)."""
    if isinstance(value, Exception):
        return value
    if isinstance(value, tuple) and len(value) == 3 and value[0] == "StudyError":
        from ocu_server.experiment.errors import StudyError

        return StudyError(str(value[1]), str(value[2]))
    return WorkerGoneError(str(value))


class SlimState:
    """The front's copy of a worker session's latest state (summary, camera pose)."""

    __slots__ = ("loa", "pose", "t", "tick")

    def __init__(self, tick: int, t: float, x: float, y: float, theta: float, loa: str) -> None:
        self.tick, self.t, self.pose, self.loa = tick, t, Pose2D(x, y, theta), loa


class WorkerHandle:
    """One worker process and its channel."""

    channel: Channel  # set once its pipe end is open

    def __init__(self, index: int, proc: BaseProcess) -> None:
        self.index = index
        self.proc = proc
        self.pid: int | None = proc.pid
        self.ready: asyncio.Future[int] = asyncio.get_running_loop().create_future()
        self.alive = True
        self.sessions: dict[str, RemoteSession] = {}
        self.studies: dict[str, StudyLink] = {}  # study sessions until their recording ends
        self.work: dict[str, float] = {}  # session id -> median tick work (s)
        self.pipe_peak = 0  # the most bytes its pipe held for the front (worker's transport)

    def load(self, fallback: float) -> float:
        return sum(self.work.get(sid, fallback) for sid in self.sessions)


class WorkerPool:
    """``n`` worker processes; places, relays to and fails over sessions."""

    def __init__(self, settings: ServerSettings, n: int) -> None:
        self.settings = settings
        self.n = n
        self.workers: list[WorkerHandle] = []
        self._rpc: dict[int, asyncio.Future[Any]] = {}
        self._ids = itertools.count(1)
        self._ctx = mp.get_context("spawn")
        self._closing = False
        self._background: set[asyncio.Task[Any]] = set()
        self.deaths = 0

    async def start(self) -> None:
        self.workers = [await self._spawn(i) for i in range(self.n)]
        await asyncio.gather(*(asyncio.wait_for(w.ready, WORKER_START_S) for w in self.workers))

    async def _spawn(self, index: int) -> WorkerHandle:
        front, back = self._ctx.Pipe(duplex=True)
        proc = self._ctx.Process(target=worker_main, name=f"ocu-worker-{index}",
                                 args=(back, index, self.settings.model_dump_json(),
                                       pipe.PIPE_LIMITS),
                                 daemon=True)
        proc.start()
        back.close()
        handle = WorkerHandle(index, proc)

        def on_batch(batch: list[Msg]) -> None:
            for msg in batch:
                try:
                    self._dispatch(handle, msg)
                except Exception:  # a bad message from a worker never costs the server
                    log.exception("worker %d: message %r failed", index, msg[:1])

        def on_eof() -> None:
            self._died(handle)

        handle.channel = await Channel.open(front, on_batch, on_eof)
        return handle

    # ------------------------------------------------------------------ worker -> front
    def _dispatch(self, w: WorkerHandle, msg: Msg) -> None:
        kind = msg[0]
        if kind == "frames":
            _, sid, frames, state = msg
            s = w.sessions.get(sid)
            if s is not None:
                s.on_frames(frames, state)
        elif kind == "foxglove":
            _, sid, time_ns, msgs = msg
            s = w.sessions.get(sid)
            if s is not None:
                s.on_foxglove(time_ns, msgs)
        elif kind == "send":
            _, sid, cid, text, droppable = msg
            s = w.sessions.get(sid)
            if s is not None:
                s.on_send(cid, text, droppable)
        elif kind == "close":
            _, sid, cid, code, reason = msg
            s = w.sessions.get(sid)
            if s is not None and (c := s.clients.get(cid)) is not None:
                c.close_after_flush(code, reason)
        elif kind == "driver":
            _, sid, driver = msg
            s = w.sessions.get(sid)
            if s is not None:
                s.on_driver(driver)
        elif kind == "rows":
            _, sid, rows = msg
            link = w.studies.get(sid)
            if link is not None:
                link.on_rows(rows)
            else:
                log.error("worker %d: rows of study session %s arrived after its end; not "
                          "written", w.index, sid)
        elif kind == "study_end":
            _, sid, status, reason, sim_time_s = msg
            if (link := w.studies.pop(sid, None)) is not None:
                link.on_end(status, reason, sim_time_s)
        elif kind == "failed":
            _, sid, reason = msg
            if (link := w.studies.pop(sid, None)) is not None:
                link.on_failed(reason)
            s = w.sessions.pop(sid, None)
            if s is not None:
                s.on_failed(reason, notify=False)  # the engine told its clients already
        elif kind == "rpc":
            _, rid, ok, value = msg
            fut = self._rpc.pop(rid, None)
            if fut is not None and not fut.done():
                if ok:
                    fut.set_result(value)
                else:
                    fut.set_exception(_rpc_error(value))
        elif kind == "load":
            w.pipe_peak = msg[2]
            w.work = {sid: v[0] for sid, v in msg[1].items()}
            for sid, (_, failed_ticks, last_error, dropped) in msg[1].items():
                if (s := w.sessions.get(sid)) is not None:
                    s.failed_ticks, s.last_error, s.pipe_dropped = failed_ticks, last_error, \
                        dropped
        elif kind == "ready":
            w.pid = msg[1]
            if not w.ready.done():
                w.ready.set_result(msg[1])

    def _died(self, w: WorkerHandle) -> None:
        """A worker's pipe closed: fail its sessions, answer its RPCs, start a new one."""
        if not w.alive:
            return
        w.alive = False
        if self._closing:
            return
        self.deaths += 1
        w.channel.close()
        with contextlib.suppress(Exception):
            w.proc.join(0.05)  # reap it if it is gone already (the exit code for the log)
            if w.proc.is_alive():  # its pipe broke but it runs on: it has no front any more
                w.proc.kill()
        code = w.proc.exitcode
        reason = f"worker process {w.index} (pid {w.pid}) died (exit code {code})"
        log.error("%s; failing its %d session(s)", reason, len(w.sessions))
        for s in list(w.sessions.values()):  # their pending RPCs (detail) fail at once
            s.fail_rpcs(WorkerGoneError(reason))
        sessions, w.sessions = list(w.sessions.values()), {}
        links, w.studies = list(w.studies.values()), {}
        for link in links:  # the study trials: incomplete, naming the worker
            try:
                link.on_failed(reason)
            except Exception:
                log.exception("worker %d: a study trial could not be marked failed", w.index)
        if not w.ready.done():
            w.ready.set_exception(WorkerGoneError(reason))
        for s in sessions:
            s.on_failed(reason, notify=True)
        task = asyncio.get_running_loop().create_task(self._respawn(w.index))
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def _respawn(self, index: int) -> None:
        try:
            w = await self._spawn(index)
            self.workers[index] = w
            await asyncio.wait_for(w.ready, WORKER_START_S)
            log.warning("worker %d restarted (pid %s)", w.index, w.pid)
        except Exception:
            log.exception("replacement worker %d did not start", index)

    # ------------------------------------------------------------------ front -> worker
    def rpc(self, w: WorkerHandle, kind: str, *args: Any) -> asyncio.Future[Any]:
        rid = next(self._ids)
        fut: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._rpc[rid] = fut
        w.channel.send((kind, rid, *args))
        return fut

    async def place(self) -> WorkerHandle:
        """The live worker with the lowest load (waits for a starting one if none is)."""
        deadline = time.monotonic() + WORKER_START_S
        while True:
            live = [w for w in self.workers if w.alive and w.ready.done()
                    and not w.ready.exception()]
            if live:
                known = sorted(v for w in live for v in w.work.values())
                fallback = known[len(known) // 2] if known else 1.0
                return min(live, key=lambda w: (w.load(fallback), len(w.sessions), w.index))
            if time.monotonic() > deadline:
                raise RuntimeError("no live worker process")
            await asyncio.sleep(0.05)

    async def create(self, sid: str, arena: str, mode: str, switcher: str, seed: int,
                     phase_s: float, on_fail: Callable[[RemoteSession], None] | None = None,
                     ) -> RemoteSession:
        w = await self.place()
        s = RemoteSession(sid, self, w, self.settings, arena_name=arena, mode=mode,
                          switcher=switcher, seed=seed, dt=1.0 / self.settings.sim_rate_hz)
        w.sessions[sid] = s
        try:
            await s.track(self.rpc(w, "create", sid, arena, mode, switcher, seed, phase_s))
        except BaseException:
            w.sessions.pop(sid, None)
            raise
        return s

    async def create_study(self, sid: str, plan: Any, mode: str, switcher: str,
                           phase_s: float) -> tuple[RemoteSession, Any]:
        """Build a study trial (``experiment.session.TrialPlan``) in the least loaded worker:
        its session (not ticking until :meth:`RemoteSession.start_study`) and the placements
        the Trial drew (for ``Store.start_trial``)."""
        w = await self.place()
        s = RemoteSession(sid, self, w, self.settings, arena_name=plan.record.arena, mode=mode,
                          switcher=switcher, seed=int(plan.seed),
                          dt=1.0 / float(plan.config.sim_rate_hz))
        s.adopted = True
        w.sessions[sid] = s
        try:
            placements = await s.track(self.rpc(w, "create_study", sid, plan, mode, switcher,
                                                phase_s))
        except BaseException:
            w.sessions.pop(sid, None)
            raise
        s.placements = placements
        return s, placements

    async def close(self) -> None:
        self._closing = True
        for w in self.workers:
            w.channel.send(("exit",))
        for w in self.workers:
            await asyncio.to_thread(w.proc.join, 10.0)
            if w.proc.is_alive():
                w.proc.kill()
            w.channel.close()


class RemoteSession:
    """A session whose engine runs in a worker process (the front's side of it).

    The interface the WebSocket route, REST and the camera use is :class:`Session`'s
    (``attach``/``detach``/``submit``, ``clients``, ``driver``, ``closed``, ``failed``,
    ``latest``, ``info``, ``detail_view``, ``stop``, listeners); a worker session has no
    ``trial`` here (the Foxglove view asks the worker for its feed: :meth:`foxglove_watch`).
    A study trial's session (``adopted``) also takes the experimenter's calls
    (:meth:`study_rpc`) and carries the placements its Trial drew (for the camera's
    :attr:`arena`).
    """

    adopted = False  # True for a study trial's session (not restartable)
    trial = None
    pipe_dropped = 0  # droppable frames its worker dropped while the pipe was congested

    def __init__(self, session_id: str, pool: WorkerPool, worker: WorkerHandle,
                 settings: ServerSettings, *, arena_name: str, mode: str, switcher: str,
                 seed: int, dt: float) -> None:
        self.id = session_id
        self.pool, self.worker = pool, worker
        self.settings = settings
        self.arena_name, self.mode, self.switcher, self.seed = arena_name, mode, switcher, seed
        self.dt = dt
        self.created = time.time()
        self.clients: dict[str, ClientConn] = {}
        self._ready: set[str] = set()  # clients whose hello arrived (frames only after it)
        self.driver: str | None = None
        self.failed: str | None = None
        self.closed = False
        self.latest: SlimState | None = None
        self.failed_ticks = 0
        self.last_error: str | None = None
        self._arena: Any = None
        self.placements: dict[str, Any] | None = None  # a study trial's victims and hazards
        self._pending: set[asyncio.Future[Any]] = set()
        self.fail_listeners: list[Callable[[Any], None]] = []
        self.close_listeners: list[Callable[[Any], None]] = []
        self.tick_listeners: list[Any] = []  # unused: a worker session sends no TrialState
        self._foxglove_sink: Callable[[int | None, list[Any]], None] | None = None

    @property
    def arena(self) -> Any:
        """The arena, loaded in the front on first use (the camera view needs it); a study
        trial's with the victims and hazards its Trial drew (``placements``)."""
        if self._arena is None:
            from ocu_server.arena import load_arena
            from ocu_server.tasks.floor_plan import with_placements

            a = load_arena(self.arena_name)
            self._arena = a if self.placements is None else with_placements(a, self.placements)
        return self._arena

    # ------------------------------------------------------------------ from the worker
    def on_frames(self, frames: list[tuple[str, bool]] | None, state: Any) -> None:
        if state is not None:
            self.latest = SlimState(*state)
        if frames:
            ready = [c for cid, c in self.clients.items() if cid in self._ready]
            for c in ready:
                for text, droppable in frames:
                    c.send(text, droppable)

    def on_foxglove(self, time_ns: int | None, msgs: list[Any]) -> None:
        """Messages of the Foxglove feed the worker runs for this session (see
        :meth:`foxglove_watch`)."""
        if self._foxglove_sink is not None:
            self._foxglove_sink(time_ns, msgs)

    def foxglove_watch(self, scan_beams: int,
                       sink: Callable[[int | None, list[Any]], None]) -> None:
        """The live Foxglove view watches this session: the worker runs its feed
        (``api.foxglove_feed``) and ``sink`` gets (simulated time ns or None, messages)."""
        self._foxglove_sink = sink
        if not self.closed:
            self.worker.channel.send(("foxglove_watch", self.id, scan_beams))

    def foxglove_unwatch(self) -> None:
        self._foxglove_sink = None
        if not self.closed:
            self.worker.channel.send(("foxglove_unwatch", self.id))

    def on_send(self, cid: str, text: str, droppable: bool) -> None:
        c = self.clients.get(cid)
        if c is not None:
            self._ready.add(cid)  # the engine's first message to a client is its hello
            c.send(text, droppable)

    def on_driver(self, driver: str | None) -> None:
        self.driver = driver
        for cid, c in self.clients.items():
            c.role = "driver" if cid == driver else "observer"

    def on_failed(self, reason: str, notify: bool) -> None:
        """The session cannot go on (its ticks failed, or its worker died)."""
        if self.failed is not None or (self.closed and not notify):
            return
        self.failed = reason
        self.closed = True
        self.worker.sessions.pop(self.id, None)
        announce_failed(self, reason, notify)

    # ------------------------------------------------------------------ RPCs
    async def track(self, fut: asyncio.Future[Any]) -> Any:
        self._pending.add(fut)
        try:
            return await fut
        finally:
            self._pending.discard(fut)

    def fail_rpcs(self, exc: Exception) -> None:
        for fut in list(self._pending):
            if not fut.done():
                fut.set_exception(exc)

    # ------------------------------------------------------------------ clients
    def attach(self, want_observer: bool = False) -> ClientConn:
        c = ClientConn(uuid.uuid4().hex[:12], self.settings.outbox_limit)
        self.clients[c.id] = c
        self.worker.channel.send(("attach", self.id, c.id, want_observer))
        return c

    def detach(self, client: ClientConn) -> None:
        self.clients.pop(client.id, None)
        self._ready.discard(client.id)
        if not self.closed:
            self.worker.channel.send(("detach", self.id, client.id))

    def submit(self, c: ClientConn, msg: ClientMessage) -> list[ErrorMessage]:
        """Forward one validated message with the front's receive time; the engine's replies
        come back as frames."""
        self.worker.channel.send(("msg", self.id, c.id, msg, time.monotonic()))
        return []

    # ------------------------------------------------------------------ lifecycle, views
    async def stop(self) -> None:
        self.closed = True
        self.worker.sessions.pop(self.id, None)
        self.worker.channel.send(("stop", self.id))
        self.fail_rpcs(WorkerGoneError(f"session {self.id} was closed"))
        announce_closed(self)

    def worker_info(self) -> dict[str, Any]:
        return {"index": self.worker.index, "pid": self.worker.pid}

    def info(self) -> dict[str, Any]:
        return session_info(self, self.worker_info())

    async def request_loa(self, loa: str) -> tuple[str, bool]:
        """The experimenter's LOA request (``Trial.request_loa``, initiator system, a person's
        choice) applied in the worker: (the LOA now, changed)."""
        if self.closed:
            raise WorkerGoneError(f"session {self.id} is closed")
        out: tuple[str, bool] = await self.track(self.pool.rpc(self.worker, "loa", self.id, loa))
        return out

    async def start_study(self, link: StudyLink) -> None:
        """Start a built study trial (its recorder and tick loop); ``link`` gets its rows."""
        self.worker.studies[self.id] = link
        try:
            await self.study_rpc("start_study")
        except BaseException:
            self.worker.studies.pop(self.id, None)
            raise

    async def study_rpc(self, kind: str, *args: Any) -> Any:
        """A study call in the worker (``study_mark``, ``study_trigger``, ``study_abort``):
        its answer; StudyError as in-process, WorkerGoneError if the session is gone."""
        if self.closed:
            raise WorkerGoneError(f"session {self.id} is closed")
        return await self.track(self.pool.rpc(self.worker, kind, self.id, *args))

    def tell(self, *msg: Any) -> None:
        """A one-way message to the worker (``study_tlx``)."""
        if not self.closed:
            self.worker.channel.send(msg)

    def fail(self, reason: str) -> None:
        """Fail the session from the front (e.g. its rows could not be written): its engine
        is stopped, clients get ``session_failed``."""
        if self.failed is not None:
            return
        self.worker.studies.pop(self.id, None)  # its link failed it: no more rows for it
        self.worker.channel.send(("stop", self.id))
        self.on_failed(reason, notify=True)
        self.fail_rpcs(WorkerGoneError(reason))

    async def detail_view(self, samples: int = 0) -> dict[str, Any]:
        if self.closed and self.failed is not None:  # its engine is gone: what the front knows
            out = self.info()
            out.update(state=None, metrics=None, timing=None)
        else:
            out = await self.track(self.pool.rpc(self.worker, "detail", self.id, samples))
            out.update({k: v for k, v in self.info().items()
                        if k in ("clients", "driver_connected", "failed", "worker")})
        out["frames"] = {c.id: {"role": c.role, "sent_states": c.sent_states,
                                "dropped_states": c.dropped_states}
                         for c in self.clients.values()}
        out["pipe_dropped_states"] = self.pipe_dropped
        return out


def resolve_workers(value: int | str | None) -> int:
    """``--workers``: a count, ``auto`` (one per CPU) or 0 (in-process engines)."""
    if value is None:
        return 0
    if isinstance(value, str):
        if value.strip().lower() == "auto":
            return max(1, _cpu_count())
        value = int(value)
    if value < 0:
        raise ValueError("workers must be >= 0 or 'auto'")
    return value


def _cpu_count() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1

