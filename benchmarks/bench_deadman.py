"""Wall-clock deadman (issue 10 item 3): time from the driver's last ``teleop`` to the first
``state`` with a zero command, in wall-clock seconds, on an idle server and under overload
(8 autonomy sessions driving to far goals + the teleop session, on this machine's cores).

Starts ``python -m ocu_server.api.serve`` as a subprocess on a free loopback port. Each trial:
the driver sends ``teleop`` (rotate in place) at 20 Hz for 1 s, then stops; we time until a
received state has ``cmd == 0``. The autonomy sessions get a far goal and an observer each, in
a separate load process. Target: <= 0.7 s (max) idle and overloaded.

Usage: ``python benchmarks/bench_deadman.py [--trials 5] [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from server_process import serve  # noqa: E402  (benchmarks/ is on sys.path as a script)

from ocu_server.client import OcuClient  # noqa: E402


async def _one(c: OcuClient) -> float:
    loop = asyncio.get_running_loop()
    end = loop.time() + 1.0
    while loop.time() < end:
        await c.teleop(0.0, 0.4)
        await asyncio.sleep(0.05)
    await c.teleop(0.0, 0.4)
    t_last = time.perf_counter()
    c.drain()
    while True:
        s = await c.next_state(10.0)
        if s.cmd.v == 0.0 and s.cmd.w == 0.0:
            return time.perf_counter() - t_last


async def _busy(url: str, sid: str) -> None:
    """Give an autonomy session a far goal (the route's last waypoint) and leave: it keeps
    planning and driving (CPU on the server) with no client of ours to slow this process."""
    async with await OcuClient.connect(url, sid, role="observer") as c:
        await c.take_over()
        arena = c.hello.arena
        wp = arena.waypoints[arena.route[-1]]
        await c.goal(wp.x, wp.y, wp.theta)
        await c.next_state()
        await c.next_state()


async def _watch(url: str, sids: list[str]) -> None:
    """The load process: one observer per busy session, reading every frame (as OCU pages
    would: the server encodes and sends for each)."""
    async def one(sid: str) -> None:
        async with await OcuClient.connect(url, sid, role="observer") as c:
            while True:
                await c.next_message(30.0)

    await asyncio.gather(*(one(s) for s in sids), return_exceptions=True)


async def bench(url: str, trials: int, overload: int) -> list[float]:
    with httpx.Client(base_url=url, timeout=60.0) as h:
        sid = h.post("/api/sessions", json={"mode": "teleop", "seed": 1}).json()["id"]
        busy = [h.post("/api/sessions", json={"mode": "autonomy", "seed": i}).json()["id"]
                for i in range(overload)]
    await asyncio.gather(*(_busy(url, b) for b in busy))
    watcher = None
    if busy:  # observers of the busy sessions, in their own process
        watcher = subprocess.Popen([sys.executable, __file__, "--load", url, ",".join(busy)],
                                   env=dict(os.environ, PYTHONPATH=str(ROOT)))
    await asyncio.sleep(2.0 if overload else 0.5)
    out: list[float] = []
    async with await OcuClient.connect(url, sid) as c:
        for _ in range(trials):
            out.append(await _one(c))
            await asyncio.sleep(0.3)
    if watcher is not None:
        watcher.terminate()
        watcher.wait(10)
    with httpx.Client(base_url=url, timeout=60.0) as h:
        for s in [sid, *busy]:
            h.delete(f"/api/sessions/{s}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--overload", type=int, default=8, help="autonomy sessions (default 8)")
    ap.add_argument("--quick", action="store_true", help="3 trials")
    ap.add_argument("--load", nargs=2, metavar=("URL", "SIDS"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.load:
        asyncio.run(_watch(args.load[0], args.load[1].split(",")))
        return
    trials = 3 if args.quick else args.trials
    with serve(["--no-camera", "--arena", "sim_maze"]) as (url, _proc):
        for label, n in (("idle", 0), (f"overloaded ({args.overload} autonomy + 1 teleop)",
                                      args.overload)):
            t = asyncio.run(bench(url, trials, n))
            print(f"last teleop -> cmd 0, {label}: max {max(t):.3f} s, "
                  f"median {sorted(t)[len(t) // 2]:.3f} s over {len(t)} (target <= 0.7 s)")


if __name__ == "__main__":
    main()
