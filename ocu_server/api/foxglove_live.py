"""Live view in Foxglove: an optional Foxglove WebSocket endpoint (``--foxglove-port``, the
optional ``foxglove-sdk``) publishing one session with the channels of the MCAP export
(:mod:`ocu_server.experiment.mcap_export`: the same topics, schemas and frames), so a lab can
watch a session in Foxglove (*Open connection* -> Foxglove WebSocket ->
``ws://127.0.0.1:PORT``) beside the OCU.

Which session: ``foxglove_session`` when set; otherwise the newest one (a study trial started
from the console runs in a new session ``trial-<id>``, so the view follows it) and, when that
closes, the newest left. On a switch, clients are told to start a new session (the timeline is
each session's simulated time, ns since its start).

Latched data (the maps, static transforms, the last plan and goal) is sent again to every
client that subscribes. Publishing never stops or slows a session: the messages are made by a
:class:`~ocu_server.api.foxglove_feed.FoxgloveFeed` in the session's tick listener where its
Trial runs (this process, or the session's worker process, which sends them over its pipe;
a congested pipe drops a tick's pose/state/scan, never its events or plan), and any error
there is logged and the view carries on.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
from collections.abc import Callable
from typing import Any

from ocu_server.api.foxglove_feed import LATCHED, TOPICS, FeedMessage, FoxgloveFeed
from ocu_server.experiment import mcap_export as fx
from ocu_server.trial.types import Event, TrialState

__all__ = ["FoxgloveLive", "start_foxglove_live"]

log = logging.getLogger("ocu_server.api.foxglove")

_POLL_S = 0.5


class FoxgloveLive:
    """A Foxglove WebSocket server that publishes one session of a :class:`SessionManager`.

    Call :meth:`start` on the server's event loop and :meth:`stop` at shutdown."""

    def __init__(self, manager: Any, *, host: str = "127.0.0.1", port: int = 8765,
                 session_id: str | None = None, scan_beams: int = 271) -> None:
        import foxglove
        from foxglove.websocket import Capability

        self.manager = manager
        self.pinned = session_id
        self.scan_beams = max(2, int(scan_beams))
        self.ctx = foxglove.Context()
        self.channels: dict[str, Any] = {}
        for topic, name in TOPICS.items():
            if name.startswith("ocu."):
                data = (fx.state_schema() if name == "ocu.State" else fx.event_schema())
                schema = foxglove.Schema(name=name, encoding="jsonschema",
                                         data=fx.dumps(data))
            else:
                schema = foxglove.Schema(name=f"foxglove.{name}", encoding="jsonschema",
                                         data=fx.foxglove_schema(name))
            self.channels[topic] = foxglove.Channel(topic, schema=schema,
                                                    message_encoding="json", context=self.ctx)
        self._lock = threading.Lock()
        self._latched: dict[str, tuple[int, bytes]] = {}
        self.server = foxglove.start_server(
            name="ocu-sim", host=host, port=port, context=self.ctx,
            server_listener=_listener(self), capabilities=[Capability.Time])
        self.port: int = int(self.server.port)
        self.watched: Any = None
        self._listener: Callable[[TrialState, list[Event]], None] | None = None
        self._task: asyncio.Task[None] | None = None
        self.published = 0
        self.errors = 0

    # -- lifecycle ----------------------------------------------------------------------------
    def start(self) -> None:
        """Begin following sessions (on the running event loop)."""
        self._task = asyncio.get_running_loop().create_task(self._follow(), name="foxglove")

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        self._detach()
        with contextlib.suppress(Exception):
            self.server.stop()

    async def _follow(self) -> None:
        while True:
            try:
                self._pick()
            except Exception:  # a viewer must never take the server down
                log.exception("Foxglove live view: choosing a session failed")
            await asyncio.sleep(_POLL_S)

    def _pick(self) -> None:
        sessions: dict[str, Any] = self.manager.sessions
        if self.pinned is not None:
            want = sessions.get(self.pinned)
            if want is not None and getattr(want, "closed", False):
                want = None
        else:
            live = [s for s in sessions.values() if not getattr(s, "closed", False)]
            want = live[-1] if live else None
        if want is not self.watched:
            self._detach()
            if want is not None:
                self._attach(want)

    def _attach(self, session: Any) -> None:
        """Watch ``session``: in-process, a feed on its tick listeners; in a worker process
        (no Trial here), the worker runs the feed and sends its messages over the pipe."""
        self.watched = session
        with self._lock:
            self._latched = {}
        with contextlib.suppress(Exception):
            self.server.clear_session(f"ocu-sim-{session.id}")
        if getattr(session, "trial", None) is None:
            session.foxglove_watch(self.scan_beams,
                                   lambda ns, msgs: self.publish_all(session, ns, msgs))
            log.info("Foxglove live view: watching session %s (worker %s)", session.id,
                     session.worker.index)
            return
        feed = FoxgloveFeed(self.scan_beams)
        self.publish_all(session, None, feed.opening(session.arena, session.trial.config.laser))

        def listener(state: TrialState, events: list[Event]) -> None:
            if self.watched is session:
                try:
                    ns, msgs = feed.tick(state, events)
                except Exception:  # never fail the session (a listener must not raise)
                    self.errors += 1
                    if self.errors <= 3:
                        log.exception("Foxglove live view: tick %d failed", state.tick)
                    return
                self.publish_all(session, ns, msgs)

        self._listener = listener
        session.tick_listeners.append(listener)
        log.info("Foxglove live view: watching session %s", session.id)

    def _detach(self) -> None:
        s, fn = self.watched, self._listener
        self.watched, self._listener = None, None
        if s is None:
            return
        if fn is not None:
            with contextlib.suppress(ValueError):
                s.tick_listeners.remove(fn)
        elif getattr(s, "trial", None) is None:
            s.foxglove_unwatch()

    # -- publishing ---------------------------------------------------------------------------
    def _publish(self, topic: str, ns: int, data: bytes) -> None:
        if topic in LATCHED:
            with self._lock:
                self._latched[topic] = (ns, data)
        self.channels[topic].log(data, log_time=ns)
        self.published += 1

    def republish_latched(self) -> None:
        """Send the latched messages again (a client subscribed)."""
        with self._lock:
            latched = list(self._latched.items())
        for topic, (ns, data) in latched:
            self.channels[topic].log(data, log_time=ns)

    def publish_all(self, session: Any, time_ns: int | None, msgs: list[FeedMessage]) -> None:
        """Publish messages of ``session`` (its feed's; ``time_ns``: the server time to
        broadcast first, the session's simulated time), if it is still the watched one."""
        if session is not self.watched:
            return
        try:
            if time_ns is not None:
                self.server.broadcast_time(time_ns)
            for topic, ns, data in msgs:
                self._publish(topic, ns, data)
        except Exception:  # never fail the session (its tick listeners must not raise)
            self.errors += 1
            if self.errors <= 3:
                log.exception("Foxglove live view: publishing session %s failed", session.id)


def _listener(live: FoxgloveLive) -> Any:
    """foxglove-sdk server callbacks (called on the SDK's own thread): a client subscribing to
    a latched topic gets the latched messages again."""
    from foxglove.websocket import ServerListener

    class Listener(ServerListener):
        def on_subscribe(self, client: Any, channel: Any) -> None:
            if getattr(channel, "topic", None) in LATCHED:
                try:
                    live.republish_latched()
                except Exception:
                    log.exception("Foxglove live view: re-sending latched messages failed")

    return Listener()


def start_foxglove_live(manager: Any, host: str, port: int,
                        session_id: str | None = None, scan_beams: int = 271
                        ) -> FoxgloveLive | None:
    """Start the live view on the running event loop; None (with a warning) when the optional
    ``foxglove-sdk`` is missing or the port is taken."""
    try:
        live = FoxgloveLive(manager, host=host, port=port, session_id=session_id,
                            scan_beams=scan_beams)
    except ImportError:
        log.warning("Foxglove live view unavailable: pip install 'ocu-sim[foxglove]'")
        return None
    except Exception as exc:  # e.g. the port is in use: the OCU itself still serves
        log.warning("Foxglove live view not started on port %d: %s", port, exc)
        return None
    live.start()
    print(f"ocu-sim: Foxglove live view at ws://{host}:{live.port} "
          "(Foxglove: Open connection -> Foxglove WebSocket)", flush=True)
    return live
