"""The session registry: create, look up, list and close sessions (one Trial each)."""

from __future__ import annotations

import asyncio
import gc
import uuid
from typing import Any

from ocu_server.api.session import Session, phase_for
from ocu_server.api.settings import ServerSettings
from ocu_server.trial import Trial


class SessionLimitError(RuntimeError):
    """The server already runs ``max_sessions`` sessions."""


class SessionManager:
    """All sessions of one server process, each isolated (own Trial, own clients, own RNG)."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.sessions: dict[str, Session] = {}
        self._created = 0
        self._lock = asyncio.Lock()

    def get(self, session_id: str) -> Session | None:
        return self.sessions.get(session_id)

    async def create(self, arena: str, mode: str, switcher: str, seed: int,
                     session_id: str | None = None) -> Session:
        """Load the arena, build the Trial (in a worker thread) and start the session.

        Raises ``ArenaError`` for an unknown/invalid arena, ``ValueError`` for a bad config or a
        duplicate id, :class:`SessionLimitError` when full.
        """
        from ocu_server.arena import load_arena
        from ocu_server.trial import TrialConfig

        async with self._lock:
            sid = self._new_id(session_id)
            config = TrialConfig(mode=mode, switcher=switcher,
                                 sim_rate_hz=self.settings.sim_rate_hz)

            def build() -> tuple[object, Trial]:
                from ocu_server.tasks.prompts import attach_task_content

                a = load_arena(arena)
                trial = Trial(a, config, seed=seed)
                # Region-triggered tasks carry their items (cards, forms) in free sessions too.
                attach_task_content(trial)
                return a, trial

            arena_obj, trial = await asyncio.to_thread(build)
            return self._add(sid, arena_obj, trial, arena, mode, switcher, seed)

    async def adopt(self, trial: Trial, arena: Any, *, arena_name: str, mode: str,
                    switcher: str, seed: int, session_id: str | None = None) -> Session:
        """Run an already built Trial (e.g. a study's planned trial) as a new session."""
        async with self._lock:
            sid = self._new_id(session_id)
            return self._add(sid, arena, trial, arena_name, mode, switcher, seed)

    def _new_id(self, session_id: str | None) -> str:
        """A free session id (the given one or a random one); call with the lock held."""
        if len(self.sessions) >= self.settings.max_sessions:
            raise SessionLimitError(f"at most {self.settings.max_sessions} sessions")
        sid = session_id or uuid.uuid4().hex[:12]
        if sid in self.sessions:
            raise ValueError(f"session {sid!r} exists")
        return sid

    def _add(self, sid: str, arena: Any, trial: Trial, arena_name: str, mode: str,
             switcher: str, seed: int) -> Session:
        period = float(trial.dt) / self.settings.time_scale
        session = Session(sid, arena, trial, self.settings, arena_name=arena_name, mode=mode,
                          switcher=switcher, seed=seed, phase_s=phase_for(self._created, period))
        self._created += 1
        self.sessions[sid] = session
        # The arena and Trial are long-lived: move them out of the collector's generations
        # so full collections stay short (they pause every session's tick loop).
        gc.freeze()
        session.start()
        return session

    async def delete(self, session_id: str) -> bool:
        """Stop and forget a session; False if unknown."""
        session = self.sessions.pop(session_id, None)
        if session is None:
            return False
        await session.stop()
        # Frozen objects are never collected: let the collector see the old Trial's cycles
        # again (the next create freezes the survivors).
        gc.unfreeze()
        return True

    async def close_all(self) -> None:
        for sid in list(self.sessions):
            await self.delete(sid)
