"""Load test of the OCU server: N sessions x M WebSocket clients for a while.

Starts ``python -m ocu_server.api.serve [--workers W]`` as a subprocess on a free loopback port
(or uses ``--url``), creates N sessions, connects M clients to each; the first one drives:

- ``--mode teleop``: sessions in mode ``hi``, LOA teleoperation; the driver sends a ``teleop``
  at 10 Hz, rotating in place so nobody hits a wall;
- ``--mode autonomy``: sessions in mode ``autonomy`` (robots driving a route): the driver sends
  the arena's route waypoints (``Arena.route_poses()``, sim_maze) as goals, the next one when a
  goal ends (succeeded or aborted; after the last, the first again), and a zero ``teleop`` at
  10 Hz, which the autonomy LOA ignores but the tick acks: that is the command -> state sample.

``--sessions`` and ``--workers`` take comma lists (one server per combination) and a table
row is printed for each. Per run it prints

- tick lateness p50 / p99 / max (ms) over all sessions (from the server's own per-tick record),
- frames delivered (% of the state frames the sessions produced while measured),
- command -> state latency p50 / p99 (ms): from sending ``teleop`` with ``seq`` until the first
  ``state`` whose ``ack`` reaches it,
- CPU of the server (the front process plus its worker processes, from /proc/<pid>/stat;
  % of one core, and per session) and of this client process.

Usage: ``python benchmarks/server_load.py [--mode autonomy] [--sessions 5,10,20]
[--workers 0,2] [--clients 1] [--duration 20]``.
Targets (2-core machine, issue 13): teleop 20 x 1 at 20 Hz: p99 lateness <= 5 ms, >= 99 %
frames, command -> state p99 <= 60 ms; autonomy 20 x 1 at 20 Hz on 2 workers: >= 99 % frames,
p99 tick lateness <= 10 ms, command -> state p99 <= 60 ms.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from websockets.exceptions import ConnectionClosed  # noqa: E402

from ocu_server.client import OcuClient  # noqa: E402


@dataclass
class ClientStats:
    frames: int = 0
    first_seq: int | None = None
    last_seq: int | None = None
    latencies: list[float] = field(default_factory=list)
    goals: int = 0
    goal_ends: dict[str, int] = field(default_factory=dict)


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


class LeanClient(OcuClient):
    """The load generator's client: :class:`OcuClient` (``connect``, ``hello``, ``teleop``,
    ``goal``, ``loa``) whose reader hands each frame, ``json.loads``-ed, straight to
    ``handler`` (no pydantic models, no queue, no task hop per frame). A real OCU parses its
    frames in a browser on another machine; this process shares the server's 2 cores, so it
    does as little as it can per frame (it still checks every state's ``seq`` and ``ack``)."""

    handler: Callable[[dict[str, Any]], None] | None = None

    async def _read(self) -> None:
        try:
            async for raw in self._ws:
                if self.handler is not None:
                    self.handler(json.loads(raw))
        except ConnectionClosed:
            pass
        finally:
            self.close_code = self._ws.close_code
            self._queue.put_nowait(None)


def _counter(stats: ClientStats, measuring: asyncio.Event, sent: dict[int, float] | None = None,
             on_other: Callable[[dict[str, Any]], None] | None = None
             ) -> Callable[[dict[str, Any]], None]:
    """A frame handler: counts state frames (``seq`` span) and command -> state latencies
    (a teleop's ``seq`` reached by a state's ``ack``) while measuring."""
    loop = asyncio.get_running_loop()

    def handle(m: dict[str, Any]) -> None:
        if m.get("type") != "state":
            if on_other is not None:
                on_other(m)
            return
        if not measuring.is_set():
            return
        now = loop.time()
        stats.frames += 1
        seq = int(m["seq"])
        if stats.first_seq is None:
            stats.first_seq = seq
        stats.last_seq = seq
        ack = m.get("ack")
        if sent and ack is not None:
            for q in [q for q in sent if q <= ack]:
                stats.latencies.append(now - sent.pop(q))

    return handle


async def _drive(c: LeanClient, stats: ClientStats, measuring: asyncio.Event,
                 stop: asyncio.Event) -> None:
    """Teleoperation: rotate in place (0.3 rad/s, turning every 2 s), a teleop at 10 Hz."""
    sent: dict[int, float] = {}
    loop = asyncio.get_running_loop()
    c.handler = _counter(stats, measuring, sent)
    await c.loa("teleoperation")
    k = 0
    while not stop.is_set() and not c.closed:
        w = 0.3 if (k // 20) % 2 == 0 else -0.3
        seq = await c.teleop(0.0, w)
        if measuring.is_set():
            sent[seq] = loop.time()
        k += 1
        await asyncio.sleep(0.1)


async def _autonomy(c: LeanClient, stats: ClientStats, measuring: asyncio.Event,
                    stop: asyncio.Event, route: list[tuple[float, float, float]],
                    delay_s: float = 0.0) -> None:
    """Goals along the route (the next when one ends; the first after ``delay_s`` s) and a
    zero teleop at 10 Hz (acked)."""
    sent: dict[int, float] = {}
    loop = asyncio.get_running_loop()
    nxt = 1 % len(route)
    pending: set[asyncio.Task[None]] = set()

    async def next_goal() -> None:
        nonlocal nxt
        await c.goal(*route[nxt])
        stats.goals += 1
        nxt = (nxt + 1) % len(route)

    def on_other(m: dict[str, Any]) -> None:
        status = m.get("status")
        if m.get("type") == "goal_status" and status in ("succeeded", "aborted"):
            stats.goal_ends[status] = stats.goal_ends.get(status, 0) + 1
            task = asyncio.create_task(next_goal())
            pending.add(task)
            task.add_done_callback(pending.discard)

    c.handler = _counter(stats, measuring, sent, on_other)
    start = loop.time() + delay_s
    started = False
    while not stop.is_set() and not c.closed:
        if not started and loop.time() >= start:
            started = True
            await next_goal()
        seq = await c.teleop(0.0, 0.0)
        if measuring.is_set():
            sent[seq] = loop.time()
        await asyncio.sleep(0.1)


async def _observe(c: LeanClient, stats: ClientStats, measuring: asyncio.Event,
                   stop: asyncio.Event) -> None:
    """An observer: counts frames only."""
    c.handler = _counter(stats, measuring)
    while not stop.is_set() and not c.closed:
        await asyncio.sleep(0.1)


def _route(arena: str) -> list[tuple[float, float, float]]:
    from ocu_server.arena import load_arena

    return [(p.x, p.y, p.theta) for p in load_arena(arena).route_poses()]


async def bench(url: str, mode: str, sessions: int, clients: int, duration: float,
                warmup: float, server_pid: int | None, arena: str,
                stagger: float = 0.0) -> dict[str, Any]:
    route = _route(arena) if mode == "autonomy" else []
    session_mode = "autonomy" if mode == "autonomy" else "hi"
    async with httpx.AsyncClient(base_url=url, timeout=120.0) as h:
        t0 = time.perf_counter()
        ids = []
        for i in range(sessions):
            r = await h.post("/api/sessions", json={"mode": session_mode, "seed": i,
                                                    "arena": arena})
            r.raise_for_status()
            ids.append(r.json()["id"])
        print(f"created {sessions} {session_mode} sessions in "
              f"{time.perf_counter() - t0:.1f} s", flush=True)
        pids = {server_pid} if server_pid else set()
        for sid in ids:
            w = (await h.get(f"/api/sessions/{sid}")).json().get("worker")
            if w and w.get("pid"):
                pids.add(int(w["pid"]))
        conns: list[tuple[LeanClient, ClientStats, bool]] = []
        for sid in ids:
            for j in range(clients):
                c = await LeanClient.connect(url, sid, role=None if j == 0 else "observer")
                assert isinstance(c, LeanClient)
                conns.append((c, ClientStats(), j == 0))
        measuring, stop = asyncio.Event(), asyncio.Event()

        starts = iter([i * stagger / max(1, sessions) for i in range(sessions)])

        def driver(c: LeanClient, st: ClientStats) -> Any:
            if mode == "autonomy":
                return _autonomy(c, st, measuring, stop, route, next(starts))
            return _drive(c, st, measuring, stop)

        tasks = [asyncio.create_task(driver(c, st) if drv else _observe(c, st, measuring, stop))
                 for c, st, drv in conns]
        await asyncio.sleep(warmup + stagger)
        per0 = {p: _cpu_seconds(p) for p in pids}
        cpu0 = sum(per0.values())
        me0 = _cpu_seconds(os.getpid())
        busy0, total0 = _machine_jiffies()
        w0 = time.perf_counter()
        measuring.set()
        await asyncio.sleep(duration)
        wall = time.perf_counter() - w0
        per1 = {p: _cpu_seconds(p) for p in pids}
        cpu1 = sum(per1.values())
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
    ends: dict[str, int] = {}
    for _, st, _ in conns:
        for k, v in st.goal_ends.items():
            ends[k] = ends.get(k, 0) + v
    server_cpu = 100.0 * (cpu1 - cpu0) / wall if pids else float("nan")
    # Ticks the sessions ran while measured (the drivers' state seq spans): CPU per session tick
    # is the figure that does not depend on how much of the machine the server got.
    ticks = sum((st.last_seq - st.first_seq + 1) for _, st, drv in conns
                if drv and st.first_seq is not None and st.last_seq is not None)
    out = {
        "sessions": sessions, "frames_pct": 100.0 * got / max(expected, 1),
        "lat_p50": float(np.percentile(lat, 50)), "lat_p99": float(np.percentile(lat, 99)),
        "lat_max": float(lat.max()),
        "cmd_p50": float(np.percentile(cmd, 50)) if cmd.size else float("nan"),
        "cmd_p99": float(np.percentile(cmd, 99)) if cmd.size else float("nan"),
        "server_cpu": server_cpu, "cpu_per_session": server_cpu / sessions,
        "cpu_ms_per_tick": 1e3 * (cpu1 - cpu0) / max(ticks, 1) if pids else float("nan"),
        "processes": len(pids), "load1": os.getloadavg()[0],
        "busy": 100.0 * (busy1 - busy0) / max(total1 - total0, 1),
    }
    print(f"sessions x clients      {sessions} x {clients} ({mode}), measured {wall:.1f} s "
          f"after {warmup:.0f} s warm-up")
    print(f"tick lateness (ms)      p50 {out['lat_p50']:.2f}  p99 {out['lat_p99']:.2f}  "
          f"max {out['lat_max']:.2f}  (n={lat.size}, late ticks {late_ticks}, "
          f"re-anchors {reanchors})")
    print(f"tick work p99 (ms)      median over sessions {np.median(work_p99):.2f}")
    nominal = wall * rate * len(conns)
    print(f"frames delivered        {out['frames_pct']:.2f} % "
          f"({got} of {expected} produced; {100.0 * got / nominal:.1f} % of the nominal "
          f"{rate:g} Hz x {len(conns)} clients)")
    if cmd.size:
        print(f"command -> state (ms)   p50 {out['cmd_p50']:.1f}  p99 {out['cmd_p99']:.1f}  "
              f"max {cmd.max():.1f}  (n={cmd.size})")
    if mode == "autonomy":
        print(f"goals                   {sum(st.goals for _, st, _ in conns)} sent, ended: "
              f"{ends}")
    if pids:
        print(f"server CPU              {server_cpu:.1f} % of one core over {len(pids)} "
              f"process(es), {out['cpu_per_session']:.2f} % per session")
        parts = [f"{'front' if p == server_pid else 'worker'} {p}: "
                 f"{100.0 * (per1[p] - per0[p]) / wall:.1f} %" for p in sorted(pids)]
        print(f"  by process            {', '.join(parts)}")
        parts = [f"{'front' if p == server_pid else 'worker'} {p}: "
                 f"{1e3 * (per1[p] - per0[p]) / max(ticks, 1):.3f}" for p in sorted(pids)]
        print(f"server CPU per tick     {out['cpu_ms_per_tick']:.3f} ms per session tick "
              f"({ticks} ticks run); by process (ms): {', '.join(parts)}")
    print(f"client CPU              {100.0 * (me1 - me0) / wall:.1f} % of one core")
    print(f"machine                 {os.cpu_count()} CPUs {out['busy']:.0f} % busy while "
          f"measured, load average {out['load1']:.2f} (other processes included)", flush=True)
    return out


def _start_server(workers: int, checkout: Path = ROOT) -> tuple[subprocess.Popen[bytes], str]:
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (str(checkout), os.environ.get("PYTHONPATH", "")) if p))
    proc = subprocess.Popen([sys.executable, "-m", "ocu_server.api.serve", "--port",
                             str(port), "--log-level", "warning", "--workers", str(workers)],
                            cwd=checkout, env=env)
    url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 120.0
    while True:
        try:
            if httpx.get(f"{url}/api/health", timeout=1.0).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("server did not start")
        time.sleep(0.2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=["teleop", "autonomy"], default="teleop")
    ap.add_argument("--sessions", default="20", help="sessions (comma list: one run each)")
    ap.add_argument("--workers", default="0",
                    help="server worker processes (comma list; 0: in-process, auto)")
    ap.add_argument("--clients", type=int, default=1, help="clients per session")
    ap.add_argument("--duration", type=float, default=20.0, help="measured seconds")
    ap.add_argument("--warmup", type=float, default=3.0, help="seconds before measuring")
    ap.add_argument("--arena", default="sim_maze")
    ap.add_argument("--url", default=None, help="use a running server instead of starting one")
    ap.add_argument("--checkout", type=Path, default=ROOT,
                    help="serve this checkout's code (paired A/B runs against another branch)")
    ap.add_argument("--stagger", type=float, default=0.0,
                    help="autonomy: session i sends its first goal after i * STAGGER / N s "
                         "(0: all robots set off at once, in lockstep along the same route)")
    args = ap.parse_args()
    rows: list[tuple[str, dict[str, Any]]] = []
    for workers in [w.strip() for w in args.workers.split(",")]:
        for n in [int(x) for x in args.sessions.split(",")]:
            proc, url = (None, args.url) if args.url else _start_server(
                int(workers) if workers != "auto" else os.cpu_count() or 1, args.checkout)
            try:
                rows.append((workers, asyncio.run(bench(
                    url, args.mode, n, args.clients, args.duration, args.warmup,
                    proc.pid if proc else None, args.arena, args.stagger))))
            finally:
                if proc is not None:
                    proc.terminate()
                    proc.wait(timeout=30)
    print(f"\n{args.mode}, {args.clients} client(s)/session, {args.duration:g} s measured"
          + (f", starts staggered over {args.stagger:g} s" if args.stagger else ""))
    print("workers sessions  frames%  lat p50  lat p99  lat max  cmd p50  cmd p99  "
          "CPU%/session  server CPU%  CPU ms/tick  load1")
    for w, r in rows:
        print(f"{w:>7} {r['sessions']:>8} {r['frames_pct']:8.2f} {r['lat_p50']:8.2f} "
              f"{r['lat_p99']:8.2f} {r['lat_max']:8.1f} {r['cmd_p50']:8.1f} {r['cmd_p99']:8.1f} "
              f"{r['cpu_per_session']:13.2f} {r['server_cpu']:12.1f} "
              f"{r['cpu_ms_per_tick']:12.3f} {r['load1']:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
