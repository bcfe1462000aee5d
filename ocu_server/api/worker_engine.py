"""The worker-process side of a multi-core server: engines (today's :class:`Session`) stepped on
the worker's own event loop, their clients relayed to the front process over a pipe.

A worker runs ``Session`` itself, unchanged, so a session behaves exactly as in-process: the
tick loop with absolute deadlines, the watchdog, the wall-clock deadman (with the *front's*
receive stamp of each teleop: ``time.monotonic()`` is CLOCK_MONOTONIC, system-wide on Linux),
the driver lease and ``ack``, input validation against the map, encoding of state / event /
layers frames and the weak-comms delay. Only its clients differ: a :class:`RelayClient` stands
for a front connection and forwards what would be queued on the socket as the final JSON text;
the front writes it as-is (no re-encoding).

Messages are small pickled tuples (see ``Worker._dispatch`` and ``WorkerPool._dispatch``); both
directions use a :class:`Channel`, an asyncio protocol on the pipe's socket: neither event loop
ever blocks on the pipe (so two full pipes cannot dead-lock each other).

Study trials (the experimenter's ``start``) run here too (``worker_study.StudyRunner``): the
recorder samples each tick in the worker and its flushes (~1 s) go to the front as ``rows``,
which only the front writes to the study database.

The worker -> front buffer is bounded (:class:`PipeLimits`): once more than ``high`` bytes wait
for the front (it does not keep up), droppable frames (state, layers) are dropped, counted, as a
socket outbox drops them; recorder rows are never dropped: they are held in the worker
(backpressure) and sent when the pipe drains; a trial whose rows were held longer than
``hold_s`` fails loudly (its rows still go out, then ``failed``: the trial is stored
``incomplete``). Past ``hard`` bytes (the front reads nothing any more) every session of the
worker fails the same way.
"""

from __future__ import annotations

import asyncio
import logging
import os
import pickle
from multiprocessing.connection import Connection
from typing import TYPE_CHECKING, Any

from ocu_server.api.pipe import Channel, Msg, PipeLimits
from ocu_server.api.session import ClientConn, Session, announce_failed
from ocu_server.api.settings import ServerSettings
from ocu_server.trial.types import TrialState

if TYPE_CHECKING:
    from ocu_server.api.worker_study import StudyRunner

log = logging.getLogger("ocu_server.api")

LOAD_REPORT_S = 1.0  # how often a worker reports its sessions' tick cost and errors (s)

# Front -> worker study calls answered as RPCs (see ``Worker._study_rpc``).
STUDY_RPCS = frozenset(("start_study", "study_mark", "study_trigger", "study_abort"))


class RelayClient(ClientConn):
    """A front connection as the engine sees it: what it sends goes over the pipe."""

    def __init__(self, client_id: str, limit: int, session_id: str, channel: Channel) -> None:
        super().__init__(client_id, limit)
        self._sid, self._ch = session_id, channel

    def send(self, text: str, droppable: bool = False) -> None:
        if self._close is None:
            if droppable and self._ch.congested:  # the front is behind: as an outbox would
                self.dropped_states += 1
                return
            self._ch.send(("send", self._sid, self.id, text, droppable))

    def close_after_flush(self, code: int, reason: str) -> None:
        if self._close is None:
            self._close = (code, reason)
            self._ch.send(("close", self._sid, self.id, code, reason))


def slim(state: TrialState | None) -> tuple[int, float, float, float, float, str] | None:
    """What the front keeps of the latest state (REST summary, camera pose)."""
    if state is None:
        return None
    p = state.pose
    return (state.tick, state.t, p.x, p.y, p.theta, state.loa)


class EngineSession(Session):
    """A :class:`Session` in a worker: broadcasts go to the front as one message per tick
    (``("frames", sid, frames, slim)``) instead of one per client; lease changes are told.
    While the pipe is congested its droppable frames (and the slim state) are dropped and
    counted in ``pipe_dropped``."""

    channel: Channel
    pipe_dropped = 0

    def _broadcast(self, frames: list[tuple[str, bool]]) -> None:
        if self.channel.congested:
            kept = [f for f in frames if not f[1]]
            self.pipe_dropped += len(frames) - len(kept)
            if kept and self.clients:
                self.channel.send(("frames", self.id, kept, None))
            return
        self.channel.send(("frames", self.id, frames if self.clients else None,
                           slim(self.latest)))

    def fail(self, reason: str) -> None:
        """Fail the session from outside its tick loop (as a session whose ticks fail)."""
        if self.closed:
            return
        self.failed = reason
        self.closed = True
        if self._task is not None:
            self._task.cancel()
        announce_failed(self, reason)

    def _set_driver(self, client_id: str | None) -> None:
        super()._set_driver(client_id)
        self.channel.send(("driver", self.id, client_id))


class Worker:
    """The engines of one worker process and the dispatch of the front's messages."""

    channel: Channel

    def __init__(self, index: int, settings: ServerSettings,
                 limits: PipeLimits | None = None) -> None:
        self.index = index
        self.settings = settings
        self.limits = limits if limits is not None else PipeLimits()
        self.sessions: dict[str, EngineSession] = {}
        self.clients: dict[tuple[str, str], RelayClient] = {}
        self.studies: dict[str, StudyRunner] = {}  # study sessions' runners (worker_study)
        self._built: dict[str, tuple[EngineSession, Any]] = {}  # studies built, not started
        self._foxglove: dict[str, Any] = {}  # sid -> its Foxglove feed's tick listener
        self.done = asyncio.Event()
        self.loop = asyncio.get_running_loop()
        self._tasks: set[asyncio.Task[Any]] = set()

    def overflow(self, size: int) -> None:
        """The front has not read ``size`` bytes (> ``limits.hard``): fail every session."""
        reason = (f"worker {self.index}: {size} bytes wait for the front process "
                  f"(limit {self.limits.hard}); it is not reading: sessions failed")
        log.error("%s", reason)
        for s in list(self.sessions.values()):
            s.fail(reason)

    def _spawn(self, coro: Any) -> None:
        task = self.loop.create_task(coro)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    def _on_batch(self, batch: list[Msg]) -> None:
        for msg in batch:
            try:
                self._dispatch(msg)
            except Exception:  # one bad message never costs the worker
                log.exception("worker %d: message %r failed", self.index, msg[:1])

    def _dispatch(self, msg: Msg) -> None:
        kind = msg[0]
        if kind == "msg":
            _, sid, cid, cmd, received = msg
            s, c = self.sessions.get(sid), self.clients.get((sid, cid))
            if s is None or c is None or s.closed:
                return
            for reply in s.submit(c, cmd, received):
                c.send(reply.model_dump_json())
        elif kind == "attach":
            _, sid, cid, observer = msg
            s = self.sessions.get(sid)
            if s is None or s.closed:
                return
            c = RelayClient(cid, self.settings.outbox_limit, sid, self.channel)
            self.clients[(sid, cid)] = c
            s.attach(observer, client=c)
        elif kind == "detach":
            _, sid, cid = msg
            c = self.clients.pop((sid, cid), None)
            s = self.sessions.get(sid)
            if s is not None and c is not None:
                s.detach(c)
        elif kind == "create":
            self._spawn(self._create(*msg[1:]))
        elif kind == "stop":
            self._spawn(self._stop(msg[1]))
        elif kind == "detail":
            _, rid, sid, samples = msg
            s = self.sessions.get(sid)
            if s is None:
                self.channel.send(("rpc", rid, False, f"no session {sid}"))
            else:
                out = s.detail_samples(samples)
                out.pop("frames", None)  # the front counts its own sockets' frames
                self.channel.send(("rpc", rid, True, out))
        elif kind == "loa":  # the experimenter's LOA request (see experimenter.session_loa)
            from ocu_server.switching import Initiator

            _, rid, sid, loa = msg
            s = self.sessions.get(sid)
            if s is None or s.closed:
                self.channel.send(("rpc", rid, False, f"no session {sid}"))
            else:
                t = s.trial
                ok = t.request_loa(t.t, loa, Initiator.SYSTEM, person=True)
                self.channel.send(("rpc", rid, True, (t.loa.value, bool(ok))))
        elif kind in STUDY_RPCS:
            self._study_rpc(msg)
        elif kind == "create_study":
            self._spawn(self._create_study(*msg[1:]))
        elif kind == "study_tlx":
            _, sid, prompt = msg
            if (runner := self.studies.get(sid)) is not None:
                runner.set_tlx(prompt)
        elif kind == "foxglove_watch":
            self._foxglove_watch(msg[1], int(msg[2]))
        elif kind == "foxglove_unwatch":
            self._foxglove_unwatch(msg[1])
        elif kind == "limits":  # new pipe bounds (tests; an operator's tuning)
            self.set_limits(msg[1])
        elif kind == "exit":
            self.done.set()

    def _foxglove_watch(self, sid: str, scan_beams: int) -> None:
        """The front's Foxglove view watches session ``sid``: run its feed here (the Trial is
        here) and send ``("foxglove", sid, time_ns, messages)``: the latched ones now, then
        each tick's (a congested pipe drops the droppable topics of a tick, never its events
        or plan)."""
        from ocu_server.api.foxglove_feed import DROPPABLE, FoxgloveFeed

        self._foxglove_unwatch(sid)
        s = self.sessions.get(sid)
        if s is None or s.closed:
            return
        feed = FoxgloveFeed(scan_beams)
        ch = self.channel
        ch.send(("foxglove", sid, None, feed.opening(s.arena, s.trial.config.laser)))

        def listener(state: TrialState, events: list[Any]) -> None:
            try:
                ns, msgs = feed.tick(state, events)
            except Exception:  # a viewer never fails the session
                log.exception("worker %d: Foxglove feed of session %s failed", self.index, sid)
                return
            if ch.congested:
                msgs = [m for m in msgs if m[0] not in DROPPABLE]
                if not msgs:
                    return
            ch.send(("foxglove", sid, ns, msgs))

        self._foxglove[sid] = listener
        s.tick_listeners.append(listener)

    def _foxglove_unwatch(self, sid: str) -> None:
        fn = self._foxglove.pop(sid, None)
        s = self.sessions.get(sid)
        if fn is not None and s is not None and fn in s.tick_listeners:
            s.tick_listeners.remove(fn)

    def set_limits(self, limits: PipeLimits) -> None:
        self.limits = limits
        for runner in self.studies.values():
            runner.limits = limits
        self.channel.set_limits(limits)

    def _study_rpc(self, msg: Msg) -> None:
        """``start_study``, ``study_mark``, ``study_trigger``, ``study_abort`` (rid, sid, ...):
        answered with ``rpc``; a StudyError as ``("StudyError", code, message)``."""
        from ocu_server.experiment.errors import StudyError

        kind, rid, sid, *args = msg
        try:
            value: Any = None
            if kind == "start_study":
                self._start_study(sid)
            else:
                runner = self.studies.get(sid)
                if runner is None or runner.session.closed:
                    raise LookupError(f"no study session {sid}")
                value = getattr(runner, kind.removeprefix("study_"))(*args)
        except StudyError as exc:
            self.channel.send(("rpc", rid, False, ("StudyError", exc.code, exc.message)))
            return
        except Exception as exc:
            self.channel.send(("rpc", rid, False, _portable(exc)))
            return
        self.channel.send(("rpc", rid, True, value))

    async def _create_study(self, rid: int, sid: str, plan: Any, mode: str, switcher: str,
                            phase_s: float) -> None:
        """Build a study trial's Trial (``experiment.session.build_planned_trial``) and its
        engine; answer the placements. It ticks from ``start_study`` on (after the front has
        marked the trial running in the store); ``stop`` drops it."""
        from ocu_server.api.encode import arena_message
        from ocu_server.experiment.session import build_planned_trial
        from ocu_server.tasks.floor_plan import placements_of

        def build() -> tuple[Any, Any]:
            trial = build_planned_trial(plan)
            return trial, arena_message(trial.arena)

        try:
            trial, amsg = await asyncio.to_thread(build)
            s = EngineSession(sid, trial.arena, trial, self.settings,
                              arena_name=plan.record.arena, mode=mode, switcher=switcher,
                              seed=int(plan.seed), phase_s=phase_s, arena_msg=amsg)
            s.adopted = True
            placements = placements_of(trial.arena)
        except Exception as exc:
            from ocu_server.experiment.errors import StudyError

            value = (("StudyError", exc.code, exc.message) if isinstance(exc, StudyError)
                     else _portable(exc))
            self.channel.send(("rpc", rid, False, value))
            return
        self._built[sid] = (s, plan)
        self.channel.send(("rpc", rid, True, placements))

    def _start_study(self, sid: str) -> None:
        from ocu_server.api.worker_study import StudyRunner

        s, plan = self._built.pop(sid)
        s.channel = self.channel
        runner = StudyRunner(s, plan, self.channel, self.limits)
        s.tick_listeners.append(runner.on_tick)
        s.fail_listeners.append(runner.on_failed)  # its rows go out before ``failed``
        s.fail_listeners.append(
            lambda x: self.channel.send(("failed", x.id, x.failed or "failed")))
        self.studies[sid] = runner
        self.sessions[sid] = s
        s.start()

    async def _create(self, rid: int, sid: str, arena: str, mode: str, switcher: str,
                      seed: int, phase_s: float) -> None:
        from ocu_server.api.encode import arena_message
        from ocu_server.arena import load_arena
        from ocu_server.tasks.prompts import attach_task_content
        from ocu_server.trial import Trial, TrialConfig

        def build() -> tuple[Any, Trial, Any]:
            a = load_arena(arena)
            config = TrialConfig(mode=mode, switcher=switcher,
                                 sim_rate_hz=self.settings.sim_rate_hz)
            trial = Trial(a, config, seed=seed)
            attach_task_content(trial)  # as SessionManager.create
            return a, trial, arena_message(a)

        try:
            a, trial, amsg = await asyncio.to_thread(build)
            s = EngineSession(sid, a, trial, self.settings, arena_name=arena, mode=mode,
                              switcher=switcher, seed=seed, phase_s=phase_s, arena_msg=amsg)
        except Exception as exc:
            self.channel.send(("rpc", rid, False, _portable(exc)))
            return
        s.channel = self.channel
        s.fail_listeners.append(
            lambda x: self.channel.send(("failed", x.id, x.failed or "failed")))
        self.sessions[sid] = s
        s.start()
        self.channel.send(("rpc", rid, True, None))

    async def _stop(self, sid: str) -> None:
        self._foxglove_unwatch(sid)
        s = self.sessions.pop(sid, None)
        self._built.pop(sid, None)
        runner = self.studies.pop(sid, None)
        if runner is not None and not runner.ended and (s is None or not s.closed):
            runner.end("aborted", "the live session was closed")  # as experimenter._on_close
        for key in [k for k in self.clients if k[0] == sid]:
            del self.clients[key]
        if s is not None:
            await s.stop()

    async def report(self) -> None:
        """Every ``LOAD_REPORT_S``: each session's mean tick work (s), failed ticks, error."""
        while True:
            await asyncio.sleep(LOAD_REPORT_S)
            load = {sid: (float(s.stats.work.percentile(50)), s.failed_ticks, s.last_error,
                          s.pipe_dropped + sum(c.dropped_states for k, c in self.clients.items()
                                               if k[0] == sid))
                    for sid, s in self.sessions.items()}
            self.channel.send(("load", load, self.channel.peak))


def _portable(exc: Exception) -> Exception:
    """``exc`` if it pickles, else a ValueError with its text (an RPC answer must arrive)."""

    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return ValueError(f"{type(exc).__name__}: {exc}")


async def _serve(conn: Connection, index: int, settings: ServerSettings,
                 limits: PipeLimits) -> None:
    w = Worker(index, settings, limits)
    w.channel = await Channel.open(conn, w._on_batch, w.done.set, limits, w.overflow)
    w.channel.send(("ready", os.getpid()))
    reporter = asyncio.create_task(w.report())
    await w.done.wait()  # the front said exit, or its end of the pipe is gone
    reporter.cancel()
    for sid in list(w.sessions):
        await w._stop(sid)
    w.channel.close()


def worker_main(conn: Connection, index: int, settings_json: str,
                limits: PipeLimits | None = None) -> None:
    """Entry point of a worker process (``multiprocessing`` spawn context)."""
    import signal

    # Ctrl-C reaches the whole process group: the front shuts the workers down in order
    # (``exit``), and a worker whose front is gone (pipe EOF) exits by itself.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    settings = ServerSettings.model_validate_json(settings_json)
    logging.basicConfig(level=settings.log_level.upper(),
                        format=f"%(levelname)s worker{index}: %(message)s")
    import gc

    gc.collect()
    gc.freeze()  # as the front's freeze_baseline: full collections scan only the sessions
    asyncio.run(_serve(conn, index, settings, limits if limits is not None else PipeLimits()))
