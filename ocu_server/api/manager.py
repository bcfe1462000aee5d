"""The session registry: create, look up, list, restart and close sessions (one Trial each).

Arena loading, Trial construction and the hello's map encoding run in a worker thread, never on
the event loop (other sessions keep ticking meanwhile). With ``settings.workers`` > 0 (after
:meth:`SessionManager.start_workers`) free sessions run in worker processes
(:class:`~ocu_server.api.workers.RemoteSession`), study trials too (:meth:`SessionManager.
adopt_plan`: built and recorded in the worker, written to the study database here).
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import gc
import logging
import time
import uuid
from collections.abc import Callable
from typing import Any

from ocu_server.api.encode import arena_message
from ocu_server.api.protocol import ArenaMsg
from ocu_server.api.session import Session, phase_for
from ocu_server.api.settings import ServerSettings
from ocu_server.api.workers import RemoteSession, StudyLink, WorkerPool, resolve_workers
from ocu_server.trial import Trial

AnySession = Session | RemoteSession

log = logging.getLogger("ocu_server.api")


class SessionLimitError(RuntimeError):
    """The server already runs ``max_sessions`` sessions."""


def _load_malloc_trim() -> Callable[[int], int] | None:
    """glibc's ``malloc_trim`` (None elsewhere: musl, macOS)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim: Callable[[int], int] = libc.malloc_trim
        return trim
    except (OSError, AttributeError):
        return None


_MALLOC_TRIM = _load_malloc_trim()


def _return_freed_heap() -> None:
    """Give the heap that a deleted session freed back to the OS. CPython returns freed memory
    to malloc, but glibc keeps it in its (per-thread) arenas, so a long-running server's RSS
    climbs in steps with the sessions built in worker threads; ``malloc_trim(0)`` releases
    it. No library offers this; it is one libc call, skipped where libc has no such call."""
    if _MALLOC_TRIM is not None:
        _MALLOC_TRIM(0)


class SessionManager:
    """All sessions of one server process, each isolated (own Trial, own clients, own RNG)."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.sessions: dict[str, AnySession] = {}
        self.pool: WorkerPool | None = None
        self._created = 0
        self._lock = asyncio.Lock()
        self._background: set[asyncio.Task[Any]] = set()
        self.last_collect_s = 0.0  # duration of the last DELETE's full collection (s)
        # Called (in a worker thread) with the id of every deleted session, e.g. to stop the
        # session's camera server at once: what holds per-session memory must let go of it.
        self.delete_hooks: list[Callable[[str], None]] = []

    def get(self, session_id: str) -> AnySession | None:
        return self.sessions.get(session_id)

    async def start_workers(self) -> None:
        """Start the worker pool (``settings.workers``; none for 0)."""
        n = resolve_workers(self.settings.workers)
        if n > 0 and self.pool is None:
            pool = WorkerPool(self.settings, n)
            await pool.start()
            self.pool = pool
            log.info("sessions run in %d worker processes", n)

    async def create(self, arena: str, mode: str, switcher: str, seed: int,
                     session_id: str | None = None) -> AnySession:
        """Load the arena, build the Trial (in a worker thread) and start the session.

        Raises ``ArenaError`` for an unknown/invalid arena, ``ValueError`` for a bad config or a
        duplicate id, :class:`SessionLimitError` when full.
        """
        from ocu_server.arena import load_arena
        from ocu_server.trial import TrialConfig

        if self.pool is not None:
            return await self._create_remote(arena, mode, switcher, seed, session_id)
        async with self._lock:
            sid = self._new_id(session_id)
            config = TrialConfig(mode=mode, switcher=switcher,
                                 sim_rate_hz=self.settings.sim_rate_hz)

            def build() -> tuple[object, Trial, ArenaMsg]:
                from ocu_server.tasks.prompts import attach_task_content

                a = load_arena(arena)
                trial = Trial(a, config, seed=seed)
                # Region-triggered tasks carry their items (cards, forms) in free sessions too.
                attach_task_content(trial)
                return a, trial, arena_message(a)

            arena_obj, trial, msg = await asyncio.to_thread(build)
            return self._add(sid, arena_obj, trial, arena, mode, switcher, seed, msg)

    async def _create_remote(self, arena: str, mode: str, switcher: str, seed: int,
                             session_id: str | None) -> RemoteSession:
        """Build and run the session in the least loaded worker process."""
        from ocu_server.arena import load_arena

        assert self.pool is not None
        await asyncio.to_thread(load_arena, arena)  # an unknown arena fails here, as in-process
        async with self._lock:
            sid = self._new_id(session_id)
            period = 1.0 / self.settings.sim_rate_hz / self.settings.time_scale
            session = await self.pool.create(sid, arena, mode, switcher, seed,
                                             phase_for(self._created, period))
            self._created += 1
            self.sessions[sid] = session
            if sid == self.settings.default_session:
                session.fail_listeners.append(self._recreate_default)
            return session

    async def adopt(self, trial: Trial, arena: Any, *, arena_name: str, mode: str,
                    switcher: str, seed: int, session_id: str | None = None) -> Session:
        """Run an already built Trial (e.g. a study's planned trial) as a new session
        (not restartable: its owner decides what a new attempt is)."""
        msg = await asyncio.to_thread(arena_message, arena)
        async with self._lock:
            sid = self._new_id(session_id)
            session = self._add(sid, arena, trial, arena_name, mode, switcher, seed, msg)
            session.adopted = True
            return session

    async def adopt_plan(self, plan: Any, begin: Callable[[Any], object], link: StudyLink, *,
                         mode: str, switcher: str, session_id: str | None = None,
                         ) -> RemoteSession:
        """Run a study's planned trial (``experiment.session.TrialPlan``) in a worker process
        (worker mode only): the worker builds it, ``begin(placements)`` marks it running in
        the store (a StudyError there drops the built trial), then it ticks and records;
        ``link`` gets its rows and its end (see ``api.worker_study``)."""
        assert self.pool is not None
        async with self._lock:
            sid = self._new_id(session_id)
            period = 1.0 / float(plan.config.sim_rate_hz) / self.settings.time_scale
            session, placements = await self.pool.create_study(
                sid, plan, mode, switcher, phase_for(self._created, period))
            try:
                begin(placements)
                await session.start_study(link)
            except BaseException:
                session.closed = True
                session.worker.sessions.pop(sid, None)
                session.worker.channel.send(("stop", sid))
                raise
            self._created += 1
            self.sessions[sid] = session
            return session

    async def restart(self, session_id: str) -> AnySession:
        """Replace a session by a fresh Trial of the same arena, config and seed under the
        same id (its clients are closed with 4410 and reconnect). ``KeyError`` if unknown,
        ``ValueError`` for an adopted (study) session."""
        old = self.sessions.get(session_id)
        if old is None:
            raise KeyError(session_id)
        if old.adopted:
            raise ValueError(f"session {session_id!r} runs a prebuilt (study) trial: abort "
                             "and retry the trial instead")
        if isinstance(old, RemoteSession):
            async with self._lock:
                if self.sessions.get(session_id) is old:
                    self.sessions.pop(session_id)
                await old.stop()
            return await self._create_remote(old.arena_name, old.mode, old.switcher, old.seed,
                                             session_id)
        config, seed, arena = old.trial.config, old.trial.seed, old.arena

        def build() -> Trial:
            return Trial(arena, config, seed=seed)

        trial = await asyncio.to_thread(build)
        async with self._lock:
            if self.sessions.get(session_id) is old:
                self.sessions.pop(session_id)
            await old.stop()
            return self._add(session_id, arena, trial, old.arena_name, old.mode, old.switcher,
                             old.seed, old.hello_arena)

    def _new_id(self, session_id: str | None) -> str:
        """A free session id (the given one or a random one); call with the lock held."""
        if len(self.sessions) >= self.settings.max_sessions:
            raise SessionLimitError(f"at most {self.settings.max_sessions} sessions")
        sid = session_id or uuid.uuid4().hex[:12]
        if sid in self.sessions:
            raise ValueError(f"session {sid!r} exists")
        return sid

    def _add(self, sid: str, arena: Any, trial: Trial, arena_name: str, mode: str,
             switcher: str, seed: int, arena_msg: ArenaMsg | None = None) -> Session:
        period = float(trial.dt) / self.settings.time_scale
        session = Session(sid, arena, trial, self.settings, arena_name=arena_name, mode=mode,
                          switcher=switcher, seed=seed, phase_s=phase_for(self._created, period),
                          arena_msg=arena_msg)
        self._created += 1
        self.sessions[sid] = session
        if sid == self.settings.default_session:
            session.fail_listeners.append(self._recreate_default)
        session.start()
        return session

    def _recreate_default(self, failed: AnySession) -> None:
        """The default session failed for good: replace it by a fresh one (same settings)."""
        async def again() -> None:
            try:
                await self.restart(failed.id)
                log.warning("default session %s failed (%s); recreated", failed.id,
                            failed.failed)
            except Exception:
                log.exception("could not recreate the default session")

        task = asyncio.get_running_loop().create_task(again())
        self._background.add(task)
        task.add_done_callback(self._background.discard)

    async def delete(self, session_id: str) -> bool:
        """Stop and forget a session; False if unknown."""
        session = self.sessions.pop(session_id, None)
        if session is None:
            return False
        await session.stop()
        for hook in self.delete_hooks:
            try:
                await asyncio.to_thread(hook, session_id)
            except Exception:
                log.exception("delete hook for session %s failed", session_id)
        # Collect the deleted session's garbage cycles now (its camera scene is ~10 MB of
        # them). Only objects created after start-up are scanned (see freeze_baseline), so
        # this stays short.
        t0 = time.perf_counter()
        gc.collect()
        _return_freed_heap()
        self.last_collect_s = time.perf_counter() - t0
        return True

    @staticmethod
    def freeze_baseline() -> None:
        """Move everything alive now (modules, the app: objects that live as long as the
        process) out of the collector's generations, so full collections, which pause every
        session's tick loop, only scan what sessions add. Called once at start-up; sessions
        are never frozen (a frozen object is never collected: a deleted session's garbage
        cycles used to be frozen by the next create and never freed)."""
        gc.collect()
        gc.freeze()

    async def close_all(self) -> None:
        for task in list(self._background):
            task.cancel()
        for sid in list(self.sessions):
            await self.delete(sid)
        if self.pool is not None:
            await self.pool.close()
            self.pool = None
