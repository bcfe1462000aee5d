"""Memory returned after ``DELETE`` (issue 10 item 14): the server's RSS after N session
create/delete cycles against its RSS after a short warm-up (target: within 20 MB for N = 200).

Starts ``python -m ocu_server.api.serve`` as a subprocess on a free loopback port; each cycle
creates a session (``sim_maze``, mode ``mi``), connects a client that reads a few states, and
deletes the session; like the page it asks for the session's camera view (a viser server per
session; ``--no-camera`` skips it). RSS from ``/proc/PID/status``.

Usage: ``python benchmarks/bench_session_memory.py [--cycles 200] [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from server_process import serve  # noqa: E402  (benchmarks/ is on sys.path as a script)

from ocu_server.client import OcuClient  # noqa: E402


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


CAMERA = True


async def cycle(url: str, h: httpx.AsyncClient, seed: int) -> None:
    sid = (await h.post("/api/sessions", json={"arena": "sim_maze", "mode": "mi",
                                               "seed": seed})).json()["id"]
    if CAMERA:  # as the page does: this starts the session's viser camera server
        await h.get(f"/api/sessions/{sid}/camera")
    async with await OcuClient.connect(url, sid) as c:
        for _ in range(3):
            await c.next_state()
    await h.delete(f"/api/sessions/{sid}")


async def run(url: str, pid: int, cycles: int, warmup: int) -> tuple[float, float, float]:
    async with httpx.AsyncClient(base_url=url, timeout=60.0) as h:
        for i in range(warmup):
            await cycle(url, h, i)
        await asyncio.sleep(1.0)
        start = rss_mb(pid)
        peak = start
        t0 = time.perf_counter()
        for i in range(cycles):
            await cycle(url, h, 1000 + i)
            peak = max(peak, rss_mb(pid))
            if (i + 1) % 50 == 0:
                print(f"  {i + 1} cycles: RSS {rss_mb(pid):.1f} MB "
                      f"({time.perf_counter() - t0:.0f} s)", flush=True)
        await asyncio.sleep(1.0)
        return start, rss_mb(pid), peak


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="50 cycles")
    ap.add_argument("--no-camera", dest="camera", action="store_false")
    args = ap.parse_args()
    global CAMERA
    CAMERA = args.camera
    cycles = 50 if args.quick else args.cycles
    with serve([] if args.camera else ["--no-camera"]) as (url, proc):
        start, end, peak = asyncio.run(run(url, proc.pid, cycles, args.warmup))
        print(f"session memory: RSS {start:.1f} MB after warm-up, {end:.1f} MB after {cycles} "
              f"create/delete cycles ({end - start:+.1f} MB; peak {peak:.1f} MB; "
              "target within 20 MB at 200)")


if __name__ == "__main__":
    main()
