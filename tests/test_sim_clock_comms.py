"""SimClock and CommsChannel."""

from __future__ import annotations

import numpy as np
import pytest

from ocu_server.sim.clock import SimClock
from ocu_server.sim.comms import CommsChannel


def test_clock_time_is_exact_and_sub_rates() -> None:
    c = SimClock(20.0)
    assert c.dt == 0.05
    c.advance(72_000)  # one hour
    assert c.t == 3600.0
    assert c.tick == 72_000
    runs = 0
    c2 = SimClock(20.0)
    for _ in range(100):
        runs += c2.every(5.0)
        c2.advance()
    assert runs == 25
    assert c2.divisor(10.0) == 2 and c2.divisor(20.0) == 1
    with pytest.raises(ValueError):
        c2.every(3.0)
    with pytest.raises(ValueError):
        c2.every(40.0)
    with pytest.raises(ValueError):
        SimClock(0.0)


def test_comms_latency_and_order() -> None:
    ch: CommsChannel[int] = CommsChannel(np.random.default_rng(0))
    for k in range(10):
        ch.send(k * 0.1, k, latency_s=0.25)
    assert ch.receive(0.2) == []
    assert ch.receive(0.35 + 1e-9) == [0, 1]
    assert ch.pending() == 8
    assert ch.receive(10.0) == list(range(2, 10))


def test_comms_drop_rate_and_determinism() -> None:
    def run(seed: int) -> list[int]:
        ch: CommsChannel[int] = CommsChannel(np.random.default_rng(seed))
        for k in range(4000):
            ch.send(0.0, k, latency_s=0.1, jitter_s=0.05, drop_rate=0.25)
        return ch.receive(100.0)

    a, b = run(5), run(5)
    assert a == b
    assert len(a) == pytest.approx(3000, abs=120)


def test_comms_jitter_fifo_never_reorders() -> None:
    ch: CommsChannel[int] = CommsChannel(np.random.default_rng(2), fifo=True)
    got: list[int] = []
    for k in range(500):
        t = k * 0.01
        ch.send(t, k, latency_s=0.05, jitter_s=0.2)
        got += ch.receive(t)
    got += ch.receive(1e9)
    assert got == list(range(500))
    free: CommsChannel[int] = CommsChannel(np.random.default_rng(2))
    for k in range(500):
        free.send(k * 0.01, k, latency_s=0.05, jitter_s=0.2)
    out = free.receive(1e9)
    assert sorted(out) == list(range(500)) and out != list(range(500))  # jitter reorders
