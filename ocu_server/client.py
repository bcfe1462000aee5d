"""``OcuClient``: an async Python client of OCU protocol v1 (tests, simulated operators, scripts).

Example::

    async with await OcuClient.connect("http://127.0.0.1:8000", "default") as c:
        await c.loa("teleoperation")
        for _ in range(20):
            await c.teleop(0.2, 0.0)
            state = await c.next_state()
        print(state.pose)

Units as in the protocol: m, m/s, rad, rad/s; ``t`` simulated seconds.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from types import TracebackType
from typing import Any
from urllib.parse import urlencode, urlsplit, urlunsplit

from websockets.asyncio.client import ClientConnection
from websockets.asyncio.client import connect as ws_connect
from websockets.exceptions import ConnectionClosed

from ocu_server.api.protocol import (
    PROTOCOL_VERSION,
    SERVER_MESSAGE,
    ErrorMessage,
    HelloMessage,
    PathMsg,
    PongMessage,
    RoleMessage,
    ServerMessage,
    StateMessage,
)


class OcuClientError(RuntimeError):
    """The connection failed or closed; ``code`` is the WebSocket close code when known."""

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.code = code


def ws_url(base_url: str, session_id: str, role: str | None = None,
           token: str | None = None) -> str:
    """``http://host:port`` (or ``ws://``) -> ``ws://host:port/ws/sessions/{id}[?role=...]``
    (``&token=...``: the server's operator token, when it has one)."""
    parts = urlsplit(base_url)
    scheme = {"http": "ws", "https": "wss"}.get(parts.scheme, parts.scheme)
    if scheme not in ("ws", "wss"):
        raise ValueError(f"base_url must be http(s):// or ws(s)://, got {base_url!r}")
    params = {k: v for k, v in (("role", role), ("token", token)) if v}
    query = urlencode(params)
    prefix = parts.path.rstrip("/")  # a server mounted under a path (reverse proxy)
    return urlunsplit((scheme, parts.netloc, f"{prefix}/ws/sessions/{session_id}", query, ""))


def check_protocol(first_frame: str | bytes) -> None:
    """Refuse a ``hello`` of another major protocol version (``protocol`` is an integer
    major version, or ``"major.minor"``) with a clear :class:`OcuClientError`."""
    try:
        raw = json.loads(first_frame)
    except ValueError:
        return  # not JSON: the hello validation reports it
    if not isinstance(raw, dict) or raw.get("type") != "hello":
        return
    version = raw.get("protocol")
    try:
        major = int(str(version).split(".", 1)[0])
    except ValueError:
        major = -1
    if major != PROTOCOL_VERSION:
        raise OcuClientError(f"the server speaks OCU protocol {version}, this client speaks "
                             f"protocol {PROTOCOL_VERSION}: update the client (or the server)")


class OcuClient:
    """One WebSocket connection to a session. Create with :meth:`connect`.

    A background reader parses every server message; they are queued in arrival order for
    :meth:`next_message` / :meth:`next_state` / :meth:`wait_for` / ``async for``. The newest
    state, path and role are also kept in :attr:`state`, :attr:`path` and :attr:`role`.
    """

    def __init__(self, ws: ClientConnection, hello: HelloMessage, max_queue: int) -> None:
        self._ws = ws
        self.hello = hello
        self.role = hello.role
        self.state: StateMessage | None = hello.state
        self.path: PathMsg | None = hello.state.path if hello.state is not None else None
        self.errors: deque[ErrorMessage] = deque(maxlen=256)
        self._queue: asyncio.Queue[ServerMessage | None] = asyncio.Queue()
        self._max_queue = max_queue
        self._pongs: dict[float, asyncio.Future[PongMessage]] = {}
        self._seq = 0
        self.close_code: int | None = None
        self.close_reason: str = ""
        self._reader = asyncio.create_task(self._read())

    # ------------------------------------------------------------------ connection
    @classmethod
    async def connect(cls, base_url: str, session_id: str = "default", *,
                      role: str | None = None, origin: str | None = None,
                      timeout: float = 10.0, max_queue: int = 10_000,
                      token: str | None = None) -> OcuClient:
        """Connect and wait for ``hello``; ``role="observer"`` never takes the driver lease;
        ``token``: the server's operator token (``--operator-token``), if it has one.

        Raises :class:`OcuClientError` (with the close code, e.g. 4404) if refused, or if the
        server speaks another major protocol version than this client.
        """
        url = ws_url(base_url, session_id, role, token)
        try:
            ws = await ws_connect(url, origin=origin, open_timeout=timeout,  # type: ignore[arg-type]
                                  max_size=8 * 1024 * 1024, compression=None)
        except (OSError, TimeoutError) as exc:
            raise OcuClientError(f"cannot connect to {url}: {exc}") from exc
        try:
            first = await asyncio.wait_for(ws.recv(), timeout)
        except ConnectionClosed as exc:
            code = exc.rcvd.code if exc.rcvd is not None else None
            reason = exc.rcvd.reason if exc.rcvd is not None else ""
            raise OcuClientError(f"connection closed: {code} {reason}", code) from None
        try:
            check_protocol(first)
        except OcuClientError:
            await ws.close()
            raise
        try:
            msg = SERVER_MESSAGE.validate_json(first)
        except ValueError as exc:
            await ws.close()
            raise OcuClientError(f"malformed hello: {exc}") from None
        if not isinstance(msg, HelloMessage):
            await ws.close()
            raise OcuClientError(f"expected hello, got {msg.type}")
        return cls(ws, msg, max_queue)

    async def close(self) -> None:
        """Close the connection (idempotent)."""
        await self._ws.close()
        self._reader.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await self._reader

    async def __aenter__(self) -> OcuClient:
        return self

    async def __aexit__(self, et: type[BaseException] | None, e: BaseException | None,
                        tb: TracebackType | None) -> None:
        await self.close()

    @property
    def closed(self) -> bool:
        return self._reader.done()

    async def _read(self) -> None:
        try:
            async for raw in self._ws:
                msg = SERVER_MESSAGE.validate_json(raw)
                if isinstance(msg, StateMessage):
                    self.state = msg
                    if msg.path is not None:
                        self.path = msg.path
                elif isinstance(msg, RoleMessage):
                    self.role = msg.role
                elif isinstance(msg, ErrorMessage):
                    self.errors.append(msg)
                elif isinstance(msg, PongMessage):
                    fut = self._pongs.pop(msg.client_time, None)
                    if fut is not None and not fut.done():
                        fut.set_result(msg)
                if self._queue.qsize() >= self._max_queue:
                    self._queue.get_nowait()  # keep the newest messages
                self._queue.put_nowait(msg)
        except ConnectionClosed:
            pass
        finally:
            self.close_code = self._ws.close_code
            self.close_reason = self._ws.close_reason or ""
            self._queue.put_nowait(None)  # wake readers: the connection is gone

    # ------------------------------------------------------------------ sending
    def _next_seq(self) -> int:
        self._seq += 1
        return self._seq

    async def send(self, message: dict[str, Any]) -> None:
        """Send one message (a dict with a ``type``) as JSON."""
        await self._ws.send(json.dumps(message, allow_nan=False))

    async def send_raw(self, data: str | bytes) -> None:
        """Send a frame verbatim (for testing the server's input validation)."""
        await self._ws.send(data)

    async def teleop(self, v: float, w: float) -> int:
        """Joystick command (m/s, rad/s); returns its ``seq`` (echoed as ``state.ack``)."""
        seq = self._next_seq()
        await self.send({"type": "teleop", "v": v, "w": w, "seq": seq})
        return seq

    async def goal(self, x: float, y: float, theta: float = 0.0) -> int:
        """Navigation goal in the world frame (m, m, rad); returns its ``seq``."""
        seq = self._next_seq()
        await self.send({"type": "goal", "x": x, "y": y, "theta": theta, "seq": seq})
        return seq

    async def cancel_goal(self) -> int:
        seq = self._next_seq()
        await self.send({"type": "cancel_goal", "seq": seq})
        return seq

    async def loa(self, name: str) -> int:
        """Request an LOA: ``teleoperation`` | ``autonomy`` | ``stop``; returns its ``seq``."""
        seq = self._next_seq()
        await self.send({"type": "loa", "loa": name, "seq": seq})
        return seq

    async def task_answer(self, answer: dict[str, Any]) -> int:
        seq = self._next_seq()
        await self.send({"type": "task_answer", "answer": answer, "seq": seq})
        return seq

    async def ping(self, timeout: float = 5.0) -> float:
        """Round-trip time (s) of a ``ping``/``pong``."""
        t0 = time.perf_counter()
        key = float(t0)
        fut: asyncio.Future[PongMessage] = asyncio.get_running_loop().create_future()
        self._pongs[key] = fut
        await self.send({"type": "ping", "client_time": key})
        try:
            await asyncio.wait_for(fut, timeout)
        finally:
            self._pongs.pop(key, None)
        return time.perf_counter() - t0

    async def take_over(self, timeout: float = 5.0) -> None:
        """Take the driver lease; returns once the server confirms the ``driver`` role."""
        await self.send({"type": "take_over"})
        await self.wait_for(lambda m: isinstance(m, RoleMessage) and m.role == "driver", timeout)

    # ------------------------------------------------------------------ receiving
    async def next_message(self, timeout: float | None = 10.0) -> ServerMessage:
        """The next server message in arrival order; raises on timeout or when closed."""
        try:
            msg = await asyncio.wait_for(self._queue.get(), timeout)
        except TimeoutError:
            raise TimeoutError(f"no message within {timeout} s") from None
        if msg is None:
            self._queue.put_nowait(None)
            raise OcuClientError(f"connection closed: {self.close_code} {self.close_reason}",
                                 self.close_code)
        return msg

    def drain(self) -> int:
        """Discard every queued message (the next ``next_*`` call waits for a fresh one)."""
        n = 0
        while not self._queue.empty():
            if self._queue.get_nowait() is None:
                self._queue.put_nowait(None)
                break
            n += 1
        return n

    async def next_state(self, timeout: float | None = 10.0) -> StateMessage:
        """The next queued ``state`` frame, in arrival order (messages before it are consumed;
        errors stay in :attr:`errors`). For the newest state use :attr:`state` or
        :meth:`drain` first."""
        msg = await self.wait_for(lambda m: isinstance(m, StateMessage), timeout)
        assert isinstance(msg, StateMessage)
        return msg

    async def wait_for(self, predicate: Callable[[ServerMessage], bool],
                       timeout: float | None = 10.0) -> ServerMessage:
        """Consume messages until ``predicate(msg)``; ``TimeoutError`` after ``timeout`` s."""
        loop = asyncio.get_running_loop()
        end = None if timeout is None else loop.time() + timeout
        while True:
            left = None if end is None else max(0.0, end - loop.time())
            if left == 0.0:
                raise TimeoutError(f"condition not met within {timeout} s")
            msg = await self.next_message(left)
            if predicate(msg):
                return msg

    async def wait_closed(self, timeout: float = 10.0) -> int | None:
        """Wait until the server closes the connection; returns the close code."""
        with contextlib.suppress(asyncio.CancelledError):
            await asyncio.wait_for(asyncio.shield(self._reader), timeout)
        return self.close_code

    def __aiter__(self) -> AsyncIterator[ServerMessage]:
        return self._iterate()

    async def _iterate(self) -> AsyncIterator[ServerMessage]:
        while True:
            try:
                yield await self.next_message(timeout=None)
            except OcuClientError:
                return
