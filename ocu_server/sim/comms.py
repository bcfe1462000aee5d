"""Latency / jitter / drop model for a communication link, on simulated time (s).

Ordering choice: items are delivered in order of their *delivery time* (latency plus jitter
drawn per item); ties keep send order. Jitter can therefore reorder items relative to send
order, as on a real UDP-like link. Use ``fifo=True`` to forbid overtaking (an item is never
delivered before one sent earlier, as on a TCP-like link).
"""

from __future__ import annotations

import heapq
import itertools
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


class CommsChannel(Generic[T]):
    """A one-way channel; ``send`` items at time t, ``receive(t)`` those whose delivery is due."""

    def __init__(self, rng: np.random.Generator, fifo: bool = False) -> None:
        self._rng = rng
        self._fifo = fifo
        self._heap: list[tuple[float, int, T]] = []
        self._seq = itertools.count()
        self._last_delivery = -np.inf
        self.sent = 0
        self.dropped = 0

    def send(self, t: float, item: T, latency_s: float = 0.0, jitter_s: float = 0.0,
             drop_rate: float = 0.0) -> bool:
        """Queue ``item`` sent at ``t`` (s); delay = latency + |N(0, jitter)|. False if dropped."""
        if latency_s < 0.0 or jitter_s < 0.0 or not 0.0 <= drop_rate <= 1.0:
            raise ValueError("latency/jitter must be >= 0 s and drop_rate in [0, 1]")
        self.sent += 1
        # always draw both numbers so the random stream does not depend on the parameters
        u = float(self._rng.random())
        j = abs(float(self._rng.normal(0.0, 1.0))) * jitter_s
        if u < drop_rate:
            self.dropped += 1
            return False
        due = t + latency_s + j
        if self._fifo:
            due = max(due, self._last_delivery)
            self._last_delivery = due
        heapq.heappush(self._heap, (due, next(self._seq), item))
        return True

    def receive(self, t: float) -> list[T]:
        """Items due at or before ``t`` (s), in delivery order."""
        out: list[T] = []
        while self._heap and self._heap[0][0] <= t:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def pending(self) -> int:
        """Number of items in flight."""
        return len(self._heap)

    def clear(self) -> None:
        """Drop everything in flight."""
        self._heap.clear()
