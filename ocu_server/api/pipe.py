"""The pipe between the server's front process and a worker process: :class:`Channel`, an asyncio
protocol on the ``multiprocessing.Pipe`` socket pair carrying length-prefixed pickled batches of
small tuples, and :class:`PipeLimits`, the bound of what waits on the worker's end for the front.

Neither event loop ever blocks on the pipe (so two full pipes cannot dead-lock each other).
With limits (the worker's end), the channel is ``congested`` while more than ``high`` bytes wait
in its transport (until they drain under ``low``; the transport's write-buffer marks), which its
senders read to drop droppable frames and hold recorder rows (``worker_engine``,
``worker_study``); past ``hard`` bytes ``on_overflow`` runs once.
"""

from __future__ import annotations

import asyncio
import logging
import os
import pickle
import socket
import struct
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

log = logging.getLogger("ocu_server.api")

Msg = tuple[Any, ...]


@dataclass(frozen=True)
class PipeLimits:
    """Bounds of the worker -> front buffer (bytes queued in the worker's transport, on top of
    the kernel's socket buffer) and of held recorder rows."""

    high: int = 1 << 20  # over this: drop droppable frames, hold recorder rows
    low: int = 1 << 18  # under this again: send normally (transport's low-water mark)
    hard: int = 64 << 20  # over this: fail every session of the worker
    hold_s: float = 30.0  # wall s a study trial's rows may be held before the trial fails
    sndbuf: int | None = None  # the socket's send buffer (SO_SNDBUF, bytes); None: the OS's


PIPE_LIMITS = PipeLimits()  # what the pool gives new workers ("limits" message: a live one)



class Channel(asyncio.Protocol):
    """A pipe end (the ``multiprocessing.Pipe`` socket pair) on the event loop: ``send`` never
    blocks (what one loop iteration sends goes out as one length-prefixed pickle of the list,
    buffered by the transport), received batches are handed to ``on_batch``; ``on_eof`` once
    the other end is gone. No threads: with a reader and a writer thread per end (GIL handoffs and
    wake-ups on every frame) the front's relay cost ~0.26-0.31 ms of CPU per tick and session,
    with this protocol ~0.18-0.23 ms (paired runs, 10 autonomy sessions, 2 workers)."""

    def __init__(self, on_batch: Callable[[list[Msg]], None], on_eof: Callable[[], None],
                 limits: PipeLimits | None = None,
                 on_overflow: Callable[[int], None] | None = None) -> None:
        self._on_batch, self._on_eof = on_batch, on_eof
        self._loop = asyncio.get_running_loop()
        self._buf = bytearray()
        self._out: list[Msg] = []
        self._transport: asyncio.Transport | None = None
        self.closed = False
        self.limits = limits
        self._on_overflow = on_overflow
        self.congested = False  # over ``limits.high`` until drained under ``limits.low``
        self.overflowed = False
        self.peak = 0  # the largest write buffer seen (bytes)

    @classmethod
    async def open(cls, conn: Connection, on_batch: Callable[[list[Msg]], None],
                   on_eof: Callable[[], None], limits: PipeLimits | None = None,
                   on_overflow: Callable[[int], None] | None = None) -> Channel:
        """``limits`` (the worker's end): bound what waits for the other end (see the module
        docstring); ``on_overflow(bytes)`` once past ``limits.hard``."""
        sock = socket.socket(fileno=os.dup(conn.fileno()))
        conn.close()
        sock.setblocking(False)
        ch = cls(on_batch, on_eof, limits, on_overflow)
        await ch._loop.connect_accepted_socket(lambda: ch, sock=sock)
        return ch

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        assert isinstance(transport, asyncio.Transport)
        self._transport = transport
        if self.limits is not None:
            self.set_limits(self.limits)

    def set_limits(self, limits: PipeLimits) -> None:
        self.limits = limits
        self.overflowed = False
        if self._transport is not None:
            self._transport.set_write_buffer_limits(high=limits.high, low=limits.low)
            sock = self._transport.get_extra_info("socket")
            if limits.sndbuf is not None and sock is not None:
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, limits.sndbuf)

    def pause_writing(self) -> None:  # the transport's buffer passed ``limits.high``
        if self.limits is not None:
            self.congested = True

    def resume_writing(self) -> None:  # ... and drained under ``limits.low``
        self.congested = False

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.closed:
            self.closed = True
            self._on_eof()

    def send(self, msg: Msg) -> None:
        if self.closed:
            return
        if not self._out:
            self._loop.call_soon(self._flush)
        self._out.append(msg)

    def _flush(self) -> None:
        out, self._out = self._out, []
        if self.closed or self._transport is None or not out:
            return
        data = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
        self._transport.write(_HEADER.pack(len(data)) + data)
        if self.limits is not None:
            size = self._transport.get_write_buffer_size()
            self.peak = max(self.peak, size)
            if size > self.limits.hard and not self.overflowed:
                self.overflowed = True
                if self._on_overflow is not None:
                    self._on_overflow(size)

    def pause_reading(self) -> None:
        """Stop reading the other end (tests: a front that does not keep up)."""
        if self._transport is not None:
            self._transport.pause_reading()

    def resume_reading(self) -> None:
        if self._transport is not None:
            self._transport.resume_reading()

    def data_received(self, data: bytes) -> None:
        buf = self._buf
        buf += data
        msgs: list[Msg] = []
        pos = 0
        while len(buf) - pos >= _HEADER.size:
            (n,) = _HEADER.unpack_from(buf, pos)
            end = pos + _HEADER.size + n
            if len(buf) < end:
                break
            try:
                msgs.extend(pickle.loads(memoryview(buf)[pos + _HEADER.size:end]))
            except Exception:  # an unreadable batch: drop it, keep the channel
                log.exception("bad message on the worker pipe")
            pos = end
        del buf[:pos]
        if msgs:
            self._on_batch(msgs)

    def close(self) -> None:
        """Send what is queued, then close."""
        self._flush()
        self.closed = True
        if self._transport is not None:
            self._transport.close()


_HEADER = struct.Struct("!I")
