"""A live session: one Trial stepped in real time, its connected clients and the driver lease.

The tick loop uses absolute deadlines: tick k is due at ``start + k * period`` on the event loop's
monotonic clock (``period = dt / time_scale``), so sleeping late never accumulates drift. A late
tick runs at once (no sleep) and its lateness is recorded; only when the loop falls more than
``max_catchup_s`` behind is the schedule re-anchored (the missed ticks are counted, not run).

Everything here runs on one asyncio event loop: command handling is synchronous and only fills the
pending input, which the next tick hands to the Trial.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
import uuid
from collections import deque
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ocu_server.api.encode import (
    arena_message,
    event_messages,
    jsonable,
    path_msg,
    scan_msg,
    state_frame,
    state_message,
    switcher_json,
)
from ocu_server.api.layers import LAYER_RATE_HZ, layers_message
from ocu_server.api.protocol import (
    ArenaMsg,
    CancelGoalCommand,
    ClientMessage,
    ErrorMessage,
    GoalCommand,
    HelloMessage,
    LayersCommand,
    LimitsMsg,
    LoaCommand,
    NegotiationCommand,
    OperatorStateCommand,
    PathMsg,
    PingCommand,
    PongMessage,
    PoseEstimateCommand,
    Role,
    RoleMessage,
    ScanMsg,
    StateMessage,
    TakeOverCommand,
    TaskAnswerCommand,
    TaskPromptMessage,
    TeleopCommand,
)
from ocu_server.api.settings import ServerSettings
from ocu_server.api.timing import TickStats
from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.intent.availability import OperatorStateSample
from ocu_server.trial import Trial
from ocu_server.trial.types import Event, OperatorInput, TrialState

log = logging.getLogger("ocu_server.api")

SERVER_NAME = "ocu-sim"
LOAS = ["stop", "teleoperation", "autonomy", "shared"]
CLOSE_SESSION_GONE = 4410
# Trial events that answer one client's request: sent to that client as an ``error``.
REFUSALS = {"loa_refused": "LOA request", "task_answer_refused": "task answer",
            "input_rejected": "input", "negotiation_refused": "negotiation answer",
            "pose_estimate_refused": "pose estimate"}
CLOSE_TOO_SLOW = 4008
SEND_TIMEOUT_S = 10.0  # a frame not written by then: the client stopped reading

SendText = Callable[[str], Awaitable[None]]
CloseFn = Callable[[int, str], Awaitable[None]]


class ClientConn:
    """One WebSocket client: its role and an outbox drained by its own sender task.

    State frames are droppable: when more than ``limit`` frames are queued (a slow client) the
    oldest queued state frame is dropped; other messages are never dropped.
    """

    def __init__(self, client_id: str, limit: int) -> None:
        self.id = client_id
        self.role: Role = "observer"
        self.limit = limit
        self._outbox: deque[tuple[str, bool]] = deque()
        self._wake = asyncio.Event()
        self._close: tuple[int, str] | None = None
        self.sent_states = 0
        self.dropped_states = 0
        self.connected_at = time.time()
        self.layers: frozenset[str] = frozenset()  # map layers it subscribed to (``layers``)

    def send(self, text: str, droppable: bool = False) -> None:
        """Queue one text frame (non-blocking)."""
        if self._close is not None:
            return
        if droppable and len(self._outbox) >= self.limit:
            for i, (_, d) in enumerate(self._outbox):
                if d:
                    del self._outbox[i]
                    self.dropped_states += 1
                    break
            else:
                self.dropped_states += 1
                return
        elif len(self._outbox) >= 16 * self.limit:
            self.close_after_flush(CLOSE_TOO_SLOW, "client too slow")
            return
        self._outbox.append((text, droppable))
        self._wake.set()

    def close_after_flush(self, code: int, reason: str) -> None:
        """Send what is queued, then close the socket with ``code``."""
        if self._close is None:
            self._close = (code, reason)
            self._wake.set()

    async def run_sender(self, send_text: SendText, close: CloseFn) -> None:
        """Drain the outbox until closed or the socket fails.

        A frame that cannot be written within ``SEND_TIMEOUT_S`` (a client that stopped
        reading) closes the connection with 4008.
        """
        try:
            while True:
                while self._outbox:
                    text, droppable = self._outbox.popleft()
                    # asyncio.timeout, not wait_for: no task per frame (wait_for's runs a loop
                    # iteration later), the same TimeoutError
                    async with asyncio.timeout(SEND_TIMEOUT_S):
                        await send_text(text)
                    if droppable:
                        self.sent_states += 1
                if self._close is not None:
                    with contextlib.suppress(Exception):
                        await asyncio.wait_for(close(*self._close), 2.0)
                    return
                self._wake.clear()
                await self._wake.wait()
        except TimeoutError:
            self._close = (CLOSE_TOO_SLOW, "client too slow")
            with contextlib.suppress(Exception):
                await asyncio.wait_for(close(*self._close), 2.0)
        except Exception:  # the socket went away; the receive loop notices and detaches
            return


@dataclass(frozen=True)
class _Action:
    """A discrete operator action (goal, cancel, LOA press, task answer) waiting for a tick."""

    inp: OperatorInput
    client: str
    ref: int | None


class _Pending:
    """Operator input accumulated between ticks.

    The teleop command is continuous: the latest one wins. Discrete actions are never merged or
    dropped: they queue and the Trial gets one per tick, in order (with the latest teleop).
    """

    MAX_ACTIONS = 32

    def __init__(self) -> None:
        self.teleop: Twist2D | None = None
        self.teleop_ref: int | None = None
        self.operator_state: OperatorStateSample | None = None  # continuous: latest wins
        self.actions: deque[_Action] = deque()

    def take(self, driver: str | None) -> tuple[OperatorInput, _Action | None, int | None]:
        """The tick's input, the action in it (if any), the highest seq of the current
        ``driver`` applied (an observer's STOP or a previous driver's action is not acked)."""
        action = self.actions.popleft() if self.actions else None
        teleop, ref = self.teleop, self.teleop_ref
        self.teleop = self.teleop_ref = None
        opstate, self.operator_state = self.operator_state, None
        if action is None:
            return OperatorInput(teleop=teleop, operator_state=opstate), None, ref
        a = action.inp
        inp = OperatorInput(teleop=teleop, goal=a.goal, cancel_goal=a.cancel_goal, loa=a.loa,
                            task_answer=a.task_answer, operator_state=opstate,
                            negotiation=a.negotiation, pose_estimate=a.pose_estimate)
        own = action.ref if action.client == driver else None
        refs = [r for r in (ref, own) if r is not None]
        return inp, action, max(refs) if refs else None


class Session:
    """One Trial under a real-time clock plus its clients. Create with :meth:`start`."""

    def __init__(self, session_id: str, arena: Any, trial: Trial, settings: ServerSettings, *,
                 arena_name: str, mode: str, switcher: str, seed: int, phase_s: float,
                 arena_msg: ArenaMsg | None = None) -> None:
        self.id = session_id
        self.arena = arena
        self.trial = trial
        self.settings = settings
        self.arena_name = arena_name
        self.mode = mode
        self.switcher = switcher
        self.seed = seed
        self.created = time.time()
        self.dt = float(trial.dt)
        self.period_s = self.dt / settings.time_scale
        self.phase_s = phase_s % self.period_s
        self.stats = TickStats(self.period_s)
        self.clients: dict[str, ClientConn] = {}
        self.driver: str | None = None
        self.failed: str | None = None
        self.closed = False
        self._pending = _Pending()
        self._ack: int | None = None
        self._arena_msg: ArenaMsg = arena_msg if arena_msg is not None else arena_message(arena)
        lim = trial.limits
        self._limits = LimitsMsg(max_v=lim.max_v, max_reverse_v=lim.max_reverse_v,
                                 max_w=lim.max_w)
        self._bounds = arena.static_map.bounds
        self._last_scan_t: float | None = None
        self._last_path_version: int | None = None
        self._scan: ScanMsg | None = None
        self._path: PathMsg | None = None
        self.latest: TrialState | None = None
        # What the latest state frame was built from; its model (hello, REST detail) is built
        # from it only when asked for (:meth:`_latest_msg`), not on every tick.
        self._latest_args: tuple[TrialState, int | None, dict[str, Any] | None] | None = None
        self._switcher_raw: dict[str, Any] | None = None
        self._switcher_json: dict[str, Any] | None = None
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, 0x0C0]))
        self._last_due = 0.0
        self._task: asyncio.Task[None] | None = None
        self._teleop_wall = -math.inf  # monotonic wall time (s) of the driver's last teleop
        self._held = False  # the loop watchdog holds the robot
        self._failures = 0  # consecutive failed ticks
        self.failed_ticks = 0
        self.last_error: str | None = None
        self.adopted = False  # a prebuilt Trial (e.g. a study's): not restartable
        # Called once if the session fails for good (e.g. to recreate the default session).
        self.fail_listeners: list[Callable[[Session], None]] = []
        # Hooks (e.g. a study recorder): called on the event loop after every tick with the
        # snapshot and that tick's events. A listener that raises fails the session (a study
        # must not go on silently without its record).
        self.tick_listeners: list[Callable[[TrialState, list[Event]], None]] = []
        # Called once when the session is stopped (DELETE or server shutdown).
        self.close_listeners: list[Callable[[Session], None]] = []

    # ---------------------------------------------------------------------- lifecycle
    def start(self) -> None:
        """Start the tick loop on the running event loop."""
        self._task = asyncio.get_running_loop().create_task(self._run(), name=f"session-{self.id}")

    async def stop(self) -> None:
        """Stop ticking and close every client with 4410."""
        self.closed = True
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
        announce_closed(self)

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        start = loop.time() + self.phase_s
        k = 0
        try:
            while not self.closed:
                deadline = start + k * self.period_s
                now = loop.time()
                if deadline > now:
                    await asyncio.sleep(deadline - now)
                    now = loop.time()
                else:
                    await asyncio.sleep(0)  # catching up: still let I/O run
                    now = loop.time()
                lateness = max(0.0, now - deadline)
                self._watchdog(lateness)
                # Further behind than the watchdog allows: give the missed ticks up (the
                # robot was held meanwhile) rather than racing through them.
                if lateness > min(self.settings.max_catchup_s, self.settings.watchdog_s):
                    skipped = int(lateness / self.period_s)
                    k += skipped
                    self.stats.reanchors += 1
                    self.stats.skipped_ticks += skipped
                try:
                    await self._tick()
                    self._failures = 0
                except _ListenerError:
                    raise
                except Exception as exc:  # this tick failed; the session goes on
                    self._failures += 1
                    self.failed_ticks += 1
                    self.last_error = f"{type(exc).__name__}: {exc}"[:500]
                    if self._failures == 1 or self.failed_ticks % 100 == 0:
                        log.exception("session %s: tick failed (%d so far)", self.id,
                                      self.failed_ticks)
                    if self._failures >= self.settings.max_failed_ticks:
                        raise
                self.stats.record(lateness, loop.time() - now)
                k += 1
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # it cannot go on; the others are not affected
            log.exception("session %s failed", self.id)
            cause = exc.__cause__ if isinstance(exc, _ListenerError) else exc
            self.failed = f"{type(cause).__name__}: {cause}"
            self.closed = True  # refuse new clients (4404); REST still shows why until DELETE
            announce_failed(self, self.failed)

    def _watchdog(self, lateness_s: float) -> None:
        """Hold the robot while the ticks run more than ``watchdog_s`` behind wall time; the
        hold is released once a tick is less than half that late again (hysteresis)."""
        if not self._held and lateness_s > self.settings.watchdog_s:
            self._held = True
            self.stats.watchdog_holds += 1
            self.trial.set_hold(f"ticks {lateness_s:.2f} s behind wall-clock time")
        elif self._held and lateness_s <= self.settings.watchdog_s / 2:
            self._held = False
            self.trial.set_hold(None)

    async def _tick(self) -> None:
        inp, action, ack = self._pending.take(self.driver)
        if ack is not None:
            self._ack = ack if self._ack is None else max(self._ack, ack)
        limit = self.settings.wall_deadman_s
        if (limit is not None and inp.teleop is None and self.trial.teleop_held
                and time.monotonic() - self._teleop_wall > limit):
            self.trial.expire_teleop(f"no teleop command for {limit:.2f} s (wall clock)")
        if self.settings.step_in_thread:
            events = await asyncio.to_thread(self.trial.step, inp)
        else:
            events = self.trial.step(inp)
        state = self.trial.snapshot()
        try:
            for fn in self.tick_listeners:
                fn(state, events)
        except Exception as exc:  # a study must not go on silently without its record
            raise _ListenerError(str(exc)) from exc
        self._publish(state, events, action)

    # ---------------------------------------------------------------------- publishing
    def _publish(self, state: TrialState, events: list[Event], action: _Action | None) -> None:
        self.latest = state
        scan = None
        if state.scan is not None and state.scan.t != self._last_scan_t:
            scan = scan_msg(state.scan, self.settings.scan_beams)
            self._last_scan_t = state.scan.t
            self._scan = scan
        path = None
        if state.path_version != self._last_path_version:
            path = path_msg(state.path, state.path_version)
            self._last_path_version = state.path_version
            self._path = path
        raw_sw = state.switcher
        try:
            same = raw_sw == self._switcher_raw  # the switcher runs at 5 Hz: mostly unchanged
        except ValueError:  # arrays inside: compare failed, convert again
            same = False
        if not same:
            self._switcher_raw = raw_sw
            self._switcher_json = switcher_json(raw_sw)
        self._latest_args = (state, self._ack, self._switcher_json)
        frames: list[tuple[str, bool]] = [
            (state_frame(state, scan, path, self._ack, self._switcher_json), True)]
        for ev in events:
            try:
                if ev.type in REFUSALS:
                    self._refused(ev, action)
                    continue
                frames.extend((m.model_dump_json(), False) for m in event_messages(ev))
            except Exception:  # one unencodable event never costs the tick or the session
                log.exception("session %s: event %r not sent", self.id, ev.type)
        self._downlink(frames, state.comms)
        self._publish_layers(state)

    def _publish_layers(self, state: TrialState) -> None:
        """``layers`` frames (~``LAYER_RATE_HZ``) to the clients that subscribed to layers, after
        this tick's state (same weak-comms delay); droppable like state frames."""
        every = max(1, round(1.0 / (LAYER_RATE_HZ * self.dt)))
        if state.tick % every:
            return
        cache: dict[frozenset[str], str] = {}
        targets = [c for c in self.clients.values() if c.layers]
        for c in targets:
            if c.layers not in cache:
                msg = layers_message(self.trial, state.t, c.layers)
                cache[c.layers] = msg.model_dump_json(exclude_unset=True)
        if not targets:
            return
        loop = asyncio.get_running_loop()

        def deliver() -> None:
            for c in targets:
                if c.id in self.clients:
                    c.send(cache[c.layers], True)

        if self._last_due <= loop.time():
            deliver()
        else:
            loop.call_at(self._last_due, deliver)

    def _refused(self, ev: Event, action: _Action | None) -> None:
        """Tell the client whose request this was (else the driver) why it was refused."""
        reason = str(ev.data.get("reason", "refused"))
        err = ErrorMessage(code=ev.type, message=f"{REFUSALS[ev.type]} refused: {reason}",
                           ref=action.ref if action is not None else None,
                           details={k: str(v) for k, v in ev.data.items()})
        target = self.clients.get(action.client) if action is not None else None
        if target is None and self.driver is not None:
            target = self.clients.get(self.driver)
        if target is not None:
            target.send(err.model_dump_json())

    def _downlink(self, frames: list[tuple[str, bool]], comms: dict[str, float] | None) -> None:
        """Deliver now, or after the weak-comms delay (latency + |N(0, jitter)|, in order).

        With ``drop_rate`` a state frame is lost (events never are: the link is TCP-like).
        """
        loop = asyncio.get_running_loop()
        now = loop.time()
        delay = 0.0
        if comms is not None:
            latency = float(comms.get("latency_ms", 0.0)) / 1e3
            jitter = float(comms.get("jitter_ms", 0.0)) / 1e3
            drop = float(comms.get("drop_rate", 0.0))
            u, z = float(self._rng.random()), float(self._rng.normal())
            delay = max(0.0, latency + abs(z) * jitter) / self.settings.time_scale
            if u < drop:
                frames = [f for f in frames if not f[1]]
        due = max(now + delay, self._last_due)
        self._last_due = due
        if due <= now:
            self._broadcast(frames)
        else:
            loop.call_at(due, self._broadcast, frames)

    def _broadcast(self, frames: list[tuple[str, bool]]) -> None:
        for c in self.clients.values():
            for text, droppable in frames:
                c.send(text, droppable)

    # ---------------------------------------------------------------------- clients
    def attach(self, want_observer: bool = False, client: ClientConn | None = None) -> ClientConn:
        """Add a client (a new one, or ``client``: a worker's relay of a front connection); it
        becomes the driver if the lease is free. Queues its ``hello``."""
        c = client if client is not None else ClientConn(uuid.uuid4().hex[:12],
                                                         self.settings.outbox_limit)
        new_driver = self.driver is None and not want_observer
        if new_driver:
            self._set_driver(c.id)
            c.role = "driver"
        self.clients[c.id] = c
        c.send(self.hello(c).model_dump_json())
        if new_driver:
            self._announce_driver("joined", skip=c.id)
        return c

    def detach(self, client: ClientConn) -> None:
        """Remove a client; a leaving driver releases the lease and the command is zeroed."""
        self.clients.pop(client.id, None)
        if self.driver == client.id:
            self._set_driver(None)
            self._announce_driver("left")

    def _set_driver(self, client_id: str | None) -> None:
        """Change the lease: the command is zeroed (never inherit a stick) and ``ack``
        restarts with the new driver's own ``seq``."""
        self.driver = client_id
        self._pending.teleop = Twist2D(0.0, 0.0)
        self._pending.teleop_ref = None
        self._teleop_wall = -math.inf
        self._ack = None

    def _announce_driver(self, reason: str, skip: str | None = None) -> None:
        """Tell every client (but ``skip``) its role and who drives now."""
        for cid, c in self.clients.items():
            if cid != skip:
                c.send(RoleMessage(role=c.role, driver=self.driver,
                                   reason=reason).model_dump_json())

    @property
    def hello_arena(self) -> ArenaMsg:
        """The arena as sent in ``hello`` (encoded once)."""
        return self._arena_msg

    def _latest_msg(self, scan: ScanMsg | None, path: PathMsg | None) -> StateMessage | None:
        """The latest state as a model, with ``scan`` and ``path`` (None before the first tick)."""
        if self._latest_args is None:
            return None
        state, ack, sw = self._latest_args
        return state_message(state, scan, path, ack, sw)

    def hello(self, c: ClientConn) -> HelloMessage:
        state = self._latest_msg(self._scan, self._path)
        return HelloMessage(server=SERVER_NAME, session=self.id, role=c.role, client_id=c.id,
                            mode=self.mode, switcher=self.switcher,
                            sim_rate_hz=1.0 / self.dt, arena=self._arena_msg,
                            limits=self._limits, loas=LOAS, state=state)

    def take_over(self, c: ClientConn) -> None:
        """Give ``c`` the driver lease; the previous driver becomes an observer."""
        old = self.driver
        if old == c.id:
            c.send(RoleMessage(role="driver", driver=c.id,
                               reason="take_over").model_dump_json())
            return
        self._set_driver(c.id)
        c.role = "driver"
        if old is not None and old in self.clients:
            self.clients[old].role = "observer"
        self._announce_driver("take_over")

    def _out_of_map(self, what: str, x: float, y: float,
                    ref: int | None) -> ErrorMessage | None:
        """``error out_of_map`` for a world point (m) outside the static map's bounds."""
        x0, y0, x1, y1 = self._bounds
        if x0 <= x <= x1 and y0 <= y <= y1:
            return None
        return ErrorMessage(code="out_of_map", ref=ref,
                            message=f"{what} ({x}, {y}) is outside the map "
                                    f"[{x0}, {x1}] x [{y0}, {y1}] m")

    def submit(self, c: ClientConn, msg: ClientMessage,
               received: float | None = None) -> list[ErrorMessage]:
        """Apply one validated client message; returns the replies (errors / warnings).

        ``received``: when the front process read it (``time.monotonic()``, s; now when None):
        the wall-clock deadman counts from there (CLOCK_MONOTONIC is system-wide on Linux)."""
        if isinstance(msg, PingCommand):
            t = self.latest.t if self.latest is not None else 0.0
            c.send(PongMessage(client_time=msg.client_time, server_time=time.time(),
                               t=round(t, 4)).model_dump_json())
            return []
        if isinstance(msg, TakeOverCommand):
            self.take_over(c)
            return []
        if isinstance(msg, LayersCommand):  # a view subscription: observers may too
            c.layers = frozenset(msg.layers)
            return []
        ref = msg.seq
        if c.id != self.driver:
            if isinstance(msg, LoaCommand) and msg.loa == "stop" and \
                    len(self._pending.actions) < self._pending.MAX_ACTIONS:
                # An emergency stop is everyone's: an observer's STOP is queued like the
                # driver's (and latches the same way).
                self._pending.actions.append(_Action(OperatorInput(loa="stop"), c.id, ref))
                return []
            return [ErrorMessage(code="not_driver", ref=ref,
                                 message="observers may only press STOP; send take_over "
                                         "to command")]
        replies: list[ErrorMessage] = []
        p = self._pending
        action: OperatorInput | None = None
        if not isinstance(msg, TeleopCommand) and len(p.actions) >= p.MAX_ACTIONS:
            return [ErrorMessage(code="busy", ref=ref, message="too many queued actions; "
                                 "wait for the next state")]
        if isinstance(msg, TeleopCommand):
            cmd, changed = self.trial.limits.clamp(Twist2D(msg.v, msg.w))
            if changed:
                replies.append(ErrorMessage(
                    code="clamped", severity="warning", ref=ref,
                    message=f"teleop clamped to the robot's limits: v={cmd.v}, w={cmd.w}",
                    details={"requested": {"v": msg.v, "w": msg.w},
                             "applied": {"v": cmd.v, "w": cmd.w},
                             "limits": self._limits.model_dump()}))
            p.teleop = cmd
            p.teleop_ref = ref
            self._teleop_wall = time.monotonic() if received is None else received
        elif isinstance(msg, GoalCommand):
            if (err := self._out_of_map("goal", msg.x, msg.y, ref)) is not None:
                return [err]
            action = OperatorInput(goal=Pose2D(msg.x, msg.y, wrap_angle(msg.theta)))
        elif isinstance(msg, PoseEstimateCommand):
            if (err := self._out_of_map("pose estimate", msg.x, msg.y, ref)) is not None:
                return [err]
            action = OperatorInput(pose_estimate=Pose2D(msg.x, msg.y, wrap_angle(msg.theta)))
        elif isinstance(msg, CancelGoalCommand):
            action = OperatorInput(cancel_goal=True)
        elif isinstance(msg, LoaCommand):
            action = OperatorInput(loa=msg.loa)
        elif isinstance(msg, TaskAnswerCommand):
            action = OperatorInput(task_answer=msg.answer)
        elif isinstance(msg, OperatorStateCommand):
            p.operator_state = OperatorStateSample(msg.focus, msg.visible, msg.idle_s, "browser")
        elif isinstance(msg, NegotiationCommand):
            action = OperatorInput(negotiation=msg.answer)
        if action is not None:
            p.actions.append(_Action(action, c.id, ref))
        return replies

    # ---------------------------------------------------------------------- REST views
    def info(self) -> dict[str, Any]:
        return session_info(self, None)  # in this process (a worker session: {"index", "pid"})

    def detail(self) -> dict[str, Any]:
        out = self.info()
        if (full := self._latest_msg(None, self._path)) is not None:
            out["state"] = full.model_dump(mode="json", exclude={"scan"})
        else:
            out["state"] = None
        try:
            out["metrics"] = jsonable(self.trial.summary())
        except Exception as exc:  # metrics are informative; never fail the request
            out["metrics"] = {"error": str(exc)}
        out["timing"] = self.stats.summary()
        out["frames"] = {c.id: {"role": c.role, "sent_states": c.sent_states,
                                "dropped_states": c.dropped_states}
                         for c in self.clients.values()}
        return out

    def detail_samples(self, samples: int = 0) -> dict[str, Any]:
        """:meth:`detail` plus the last ``samples`` tick lateness samples (ms) as
        ``timing.lateness_ms``."""
        out = self.detail()
        if samples:
            lat = self.stats.lateness.values()[-samples:] * 1e3
            out["timing"]["lateness_ms"] = [round(float(x), 3) for x in lat]
        return out

    async def detail_view(self, samples: int = 0) -> dict[str, Any]:
        """The REST detail (``GET /api/sessions/{id}``); a worker session's asks its worker."""
        return self.detail_samples(samples)


def announce_failed(s: Any, reason: str, notify: bool = True) -> None:
    """A session that cannot go on (in-process, or a worker's seen from the front): tell every
    client why and close it with 1011 (unless ``notify`` is false), then run its fail
    listeners."""
    if notify:
        for c in list(s.clients.values()):
            c.send(ErrorMessage(code="session_failed", message=reason + " (restart "
                                f"with POST /api/sessions/{s.id}/restart)").model_dump_json())
            c.close_after_flush(1011, "session failed")
    for fn in s.fail_listeners:
        try:
            fn(s)
        except Exception:
            log.exception("fail listener of session %s failed", s.id)


def announce_closed(s: Any) -> None:
    """A stopped session (in-process, or a worker's seen from the front): run its close
    listeners, then tell every client and close it with 4410 after what is queued."""
    for fn in s.close_listeners:
        try:
            fn(s)
        except Exception:
            log.exception("close listener of session %s failed", s.id)
    for c in list(s.clients.values()):
        c.send(ErrorMessage(code="session_closed",
                            message=f"session {s.id} was closed").model_dump_json())
        c.close_after_flush(CLOSE_SESSION_GONE, "session closed")


def session_info(s: Any, worker: dict[str, Any] | None) -> dict[str, Any]:
    """The REST summary of a session, in-process (:class:`Session`) or in a worker (the front's
    ``RemoteSession``, whose ``latest`` is its slim copy with ``tick`` and ``t``)."""
    last = s.latest
    return {
        "id": s.id, "arena": s.arena_name, "mode": s.mode,
        "switcher": s.switcher, "seed": s.seed, "sim_rate_hz": 1.0 / s.dt,
        "created": s.created, "clients": len(s.clients),
        "driver_connected": s.driver is not None,
        "tick": last.tick if last is not None else 0, "t": last.t if last is not None else 0.0,
        "failed": s.failed, "failed_ticks": s.failed_ticks,
        "last_error": s.last_error, "ws": f"/ws/sessions/{s.id}",
        "worker": worker,
    }


class _ListenerError(RuntimeError):
    """A tick listener raised: fatal for the session (a study must keep its record)."""


def send_prompt(session: Any, prompt: dict[str, Any],
                skip: set[str] | frozenset[str] = frozenset()) -> set[str]:
    """A ``task_prompt`` (stamped with the session's latest time) to each client of
    ``session`` (in-process or a worker's engine) not in ``skip``; returns the ids of all its
    clients (what has had it now)."""
    t = session.latest.t if session.latest is not None else 0.0
    text = TaskPromptMessage(t=round(t, 4), prompt=prompt).model_dump_json()
    for cid, c in list(session.clients.items()):
        if cid not in skip:
            c.send(text)
    return set(session.clients)


def phase_for(index: int, period_s: float) -> float:
    """Spread sessions' tick phases over the period (golden-ratio sequence), s."""
    return math.fmod(index * 0.6180339887498949, 1.0) * period_s
