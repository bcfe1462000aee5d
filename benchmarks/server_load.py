"""Load test of the OCU server: N sessions x M WebSocket clients for a while.

Starts ``python -m ocu_server.api.serve`` as a subprocess on a free loopback port (or uses
``--url``), creates N sessions, connects M clients to each (the first one drives: it sends a
``teleop`` at 10 Hz, rotating in place so nobody hits a wall), and prints

- tick lateness p50 / p99 / max (ms) over all sessions (from the server's own per-tick record),
- frames delivered (% of the state frames the sessions produced while measured),
- command -> state latency p50 / p99 (ms): from sending ``teleop`` with ``seq`` until the first
  ``state`` whose ``ack`` reaches it,
- CPU of the server process (% of one core) and of this client process.

Usage: ``python benchmarks/server_load.py [--sessions 20] [--clients 1] [--duration 20]``.
Target (2-core machine): 20 x 1 at 20 Hz: p99 lateness <= 5 ms, >= 99 % frames,
command -> state p99 <= 60 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ocu_server.client import OcuClient  # noqa: E402


@dataclass
class ClientStats:
    frames: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    latencies: list[float] = field(default_factory=list)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _machine_jiffies() -> tuple[int, int]:
    """(busy, total) jiffies of all CPUs since boot, from /proc/stat."""
    vals = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    idle = vals[3] + vals[4]  # idle + iowait
    return sum(vals) - idle, sum(vals)


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


async def _drive(c: OcuClient, stats: ClientStats, measuring: asyncio.Event,
                 stop: asyncio.Event) -> None:
    sent: dict[int, float] = {}
    pending_seq = 0
    loop = asyncio.get_running_loop()

    async def sender() -> None:
        nonlocal pending_seq
        await c.loa("teleoperation")
        k = 0
        while not stop.is_set():
            w = 0.3 if (k // 20) % 2 == 0 else -0.3
            seq = await c.teleop(0.0, w)
            if measuring.is_set():
                sent[seq] = loop.time()
            k += 1
            await asyncio.sleep(0.1)

    task = asyncio.create_task(sender())
    try:
        await _count(c, stats, measuring, stop, sent)
    finally:
        task.cancel()


async def _count(c: OcuClient, stats: ClientStats, measuring: asyncio.Event,
                 stop: asyncio.Event, sent: dict[int, float] | None = None) -> None:
    loop = asyncio.get_running_loop()
    while not stop.is_set():
        try:
            s = await c.next_state(1.0)
        except TimeoutError:
            continue
        if not measuring.is_set():
            continue
        now = loop.time()
        stats.frames += 1
        if stats.first_seq is None:
            stats.first_seq = s.seq
        stats.last_seq = s.seq
        if sent and s.ack is not None:
            for seq in [q for q in sent if q <= s.ack]:
                stats.latencies.append(now - sent.pop(seq))


async def bench(url: str, sessions: int, clients: int, duration: float, warmup: float,
                server_pid: int | None) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=120.0) as h:
        t0 = time.perf_counter()
        ids = []
        for i in range(sessions):
            r = await h.post("/api/sessions", json={"mode": "hi", "seed": i})
            r.raise_for_status()
            ids.append(r.json()["id"])
        print(f"created {sessions} sessions in {time.perf_counter() - t0:.1f} s", flush=True)
        conns: list[tuple[OcuClient, ClientStats, bool]] = []
        for sid in ids:
            for j in range(clients):
                c = await OcuClient.connect(url, sid, role=None if j == 0 else "observer")
                conns.append((c, ClientStats(), j == 0))
        measuring, stop = asyncio.Event(), asyncio.Event()
        tasks = [asyncio.create_task(_drive(c, st, measuring, stop) if drv
                                     else _count(c, st, measuring, stop))
                 for c, st, drv in conns]
        await asyncio.sleep(warmup)
        cpu0 = _cpu_seconds(server_pid) if server_pid else 0.0
        me0 = _cpu_seconds(os.getpid())
        busy0, total0 = _machine_jiffies()
        w0 = time.perf_counter()
        measuring.set()
        await asyncio.sleep(duration)
        wall = time.perf_counter() - w0
        cpu1 = _cpu_seconds(server_pid) if server_pid else 0.0
        me1 = _cpu_seconds(os.getpid())
        busy1, total1 = _machine_jiffies()
        stop.set()
        await asyncio.gather(*tasks, return_exceptions=True)
        rate = conns[0][0].hello.sim_rate_hz
        n_ticks = int(duration * rate)
        lateness: list[float] = []
        work_p99: list[float] = []
        late_ticks = reanchors = 0
        for sid in ids:
            d = (await h.get(f"/api/sessions/{sid}", params={"samples": n_ticks})).json()
            lateness.extend(d["timing"]["lateness_ms"])
            work_p99.append(d["timing"]["work_p99_ms"])
            late_ticks += d["timing"]["late_ticks"]
            reanchors += d["timing"]["reanchors"]
        for c, _, _ in conns:
            await c.close()
        for sid in ids:
            await h.delete(f"/api/sessions/{sid}")

    lat = np.asarray(lateness)
    expected = sum((st.last_seq - st.first_seq + 1) for _, st, _ in conns
                   if st.first_seq is not None and st.last_seq is not None)
    got = sum(st.frames for _, st, _ in conns)
    cmd = np.asarray([x for _, st, _ in conns for x in st.latencies]) * 1e3
    print(f"sessions x clients      {sessions} x {clients}, measured {wall:.1f} s "
          f"after {warmup:.0f} s warm-up")
    print(f"tick lateness (ms)      p50 {np.percentile(lat, 50):.2f}  "
          f"p99 {np.percentile(lat, 99):.2f}  max {lat.max():.2f}  (n={lat.size}, "
          f"late ticks {late_ticks}, re-anchors {reanchors})")
    print(f"tick work p99 (ms)      median over sessions {np.median(work_p99):.2f}")
    nominal = wall * rate * len(conns)
    print(f"frames delivered        {100.0 * got / max(expected, 1):.2f} % "
          f"({got} of {expected} produced; {100.0 * got / nominal:.1f} % of the nominal "
          f"{rate:g} Hz x {len(conns)} clients)")
    if cmd.size:
        print(f"command -> state (ms)   p50 {np.percentile(cmd, 50):.1f}  "
              f"p99 {np.percentile(cmd, 99):.1f}  max {cmd.max():.1f}  (n={cmd.size})")
    if server_pid:
        print(f"server CPU              {100.0 * (cpu1 - cpu0) / wall:.1f} % of one core")
    print(f"client CPU              {100.0 * (me1 - me0) / wall:.1f} % of one core")
    busy = 100.0 * (busy1 - busy0) / max(total1 - total0, 1)
    print(f"machine                 {os.cpu_count()} CPUs {busy:.0f} % busy while measured, "
          f"load average {os.getloadavg()[0]:.2f} (other processes included)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", type=int, default=20)
    ap.add_argument("--clients", type=int, default=1, help="clients per session")
    ap.add_argument("--duration", type=float, default=20.0, help="measured seconds")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds before measuring")
    ap.add_argument("--url", default=None, help="use a running server instead of starting one")
    args = ap.parse_args()
    proc = None
    url = args.url
    if url is None:
        port = _free_port()
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(
            p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p))
        proc = subprocess.Popen([sys.executable, "-m", "ocu_server.api.serve", "--port",
                                 str(port), "--log-level", "warning"], cwd=ROOT, env=env)
        url = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 120.0
        while True:
            try:
                if httpx.get(f"{url}/api/health", timeout=1.0).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise SystemExit("server did not start")
            time.sleep(0.2)
    try:
        asyncio.run(bench(url, args.sessions, args.clients, args.duration, args.warmup,
                          proc.pid if proc else None))
    finally:
        if proc is not None:
            proc.terminate()
            proc.wait(timeout=20)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
