"""Never block the event loop (issue 10 item 6): the largest gap between two ``state`` frames
of a watched session (20 Hz: 50 ms nominal) while 5 study trials start, and while sessions
are created, deleted and a trial's metrics are computed; against the same watch while idle.

Starts ``python -m ocu_server.api.serve`` as a subprocess on a free loopback port with a
temporary database. Usage: ``python benchmarks/bench_event_loop.py [--quick]``.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from server_process import serve  # noqa: E402  (benchmarks/ is on sys.path as a script)

from ocu_server.client import OcuClient  # noqa: E402

TOKEN = "bench-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}



async def watch_gap(url: str, action: Callable[[], Awaitable[None]]) -> float:
    """Largest state-frame gap (s) on ``default`` while ``action`` runs."""
    async with await OcuClient.connect(url, "default", role="observer") as c:
        await c.next_state()
        done = asyncio.Event()
        gap = 0.0

        async def measure() -> None:
            nonlocal gap
            last = time.perf_counter()
            while not done.is_set():
                await c.next_state(10.0)
                now = time.perf_counter()
                gap = max(gap, now - last)
                last = now

        task = asyncio.create_task(measure())
        await asyncio.sleep(0.3)
        await action()
        await asyncio.sleep(0.3)
        done.set()
        await task
        return gap


async def bench(url: str, n: int) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=120.0, headers=AUTH) as h:
        study = {"name": "loopbench", "arena": "sim_maze", "localisation": "amcl",
                 "conditions": [{"name": "MI", "mode": "mi", "switcher": "fuzzy"}],
                 "training": None}
        (await h.post("/api/experiment/studies", json=study)).raise_for_status()
        for i in range(n):
            (await h.post("/api/experiment/studies/loopbench/participants",
                          json={"code": f"P{i:02d}"})).raise_for_status()
        trials: list[int] = []

        async def idle() -> None:
            await asyncio.sleep(2.0)

        async def start_trials() -> None:
            for i in range(n):
                r = await h.post(f"/api/experiment/studies/loopbench/participants/P{i:02d}/start")
                r.raise_for_status()
                trials.append(r.json()["trial"]["id"])

        async def sessions() -> None:
            for i in range(n):
                sid = (await h.post("/api/sessions", json={"seed": i})).json()["id"]
                await h.delete(f"/api/sessions/{sid}")

        async def metrics() -> None:
            for tid in trials:
                await h.get(f"/api/experiment/trials/{tid}/metrics")

        for label, action in (("idle", idle), (f"{n} study trials starting", start_trials),
                              (f"{n} sessions created + deleted", sessions),
                              (f"metrics of {n} trials", metrics)):
            gap = await watch_gap(url, action)
            print(f"largest state gap on a watched session, {label}: {gap * 1e3:.0f} ms "
                  "(nominal 50 ms)", flush=True)
        for tid in trials:
            await h.post(f"/api/experiment/trials/{tid}/abort")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--quick", action="store_true", help="3 trials")
    args = ap.parse_args()
    n = 3 if args.quick else args.trials
    with tempfile.TemporaryDirectory() as tmp, \
            serve(["--no-camera", "--db", str(Path(tmp) / "bench.sqlite3")],
                  env={"OCU_SIM_TOKEN": TOKEN}) as (url, _proc):
        asyncio.run(bench(url, n))


if __name__ == "__main__":
    main()
