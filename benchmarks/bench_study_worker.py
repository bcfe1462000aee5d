"""Where a live study trial's recording costs CPU (issue 13 item 1: study trials in workers).

``headless``: one study trial (sim_maze, autonomy along the route by the waypoints operator,
the study's default recording: every sample, decimated scans, plans) stepped as fast as
possible; per tick, in ms of CPU (``time.process_time``):
- ``record``: ``TrialRecorder.record`` (the sampling, scan and plan encoding): the worker's
  cost in the chosen design, the front's in-process;
- the chosen design's front cost: unpickling each flush's ``LogRows`` + ``Store.append_log``,
  and the worker's extra: pickling them (both per tick, amortised over the ~1 s flushes);
- the alternative (the worker sends every tick's ``TrialState`` and the front records): pickle
  + unpickle of the state per tick, on top of which the front would pay ``record``.

``server``: real servers (``ocu-sim serve --workers W``, the checkout given by ``--tree``, the
default session deleted), one study trial started by the experimenter's REST API and driven by
one client (autonomy, route goals) at real time; CPU (utime + stime, /proc) of the front and of
its worker processes per tick of the trial over ``--duration`` s. ``--ab OTHER`` alternates
runs of this checkout and OTHER (A B A B) and prints medians.

    python benchmarks/bench_study_worker.py [headless]
    python benchmarks/bench_study_worker.py server --workers 1 --ab /path/to/main --pairs 2
"""

from __future__ import annotations

import argparse
import asyncio
import os
import pickle
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
TOKEN = "bench-token-0123456789"

STUDY: dict[str, Any] = {
    "name": "bench_live", "arena": "sim_maze", "training": None, "localisation": "amcl",
    "conditions": [{"name": "AUTO", "mode": "autonomy", "switcher": "none"}],
    "trial_time_limit_s": 900.0}


def headless(ticks: int) -> None:
    from ocu_server.experiment.recorder import LogRows, TrialRecorder
    from ocu_server.experiment.session import prepare_trial
    from ocu_server.experiment.store import Store
    from ocu_server.experiment.study import parse_study
    from ocu_server.trial.runner import make_operator

    tmp = Path(tempfile.mkdtemp())
    store = Store(tmp / "a.sqlite3")
    store.create_study(parse_study(STUDY))
    store.register_participant("bench_live", "P01")
    tr = store.next_trial("bench_live", "P01")
    assert tr is not None
    run = prepare_trial(store, tr.id, simulated=True)
    flushed: list[LogRows] = []
    rec = TrialRecorder(None, tr.id, recording=run.study.recording,
                        config=run.trial.config.model_dump(mode="json"), sink=flushed.append,
                        commit_every_wall_s=1e9)  # flush on simulated time only (~1 s)
    op = make_operator("waypoints", run.trial.arena, 0)
    cpu = time.process_time
    t_rec = t_dump = t_load = 0.0
    events: list[Any] = []
    for _ in range(ticks):
        events = run.trial.step(op.act(run.trial.snapshot(), events))
        state = run.trial.snapshot()
        a = cpu()
        rec.record(state, events)
        b = cpu()
        blob = pickle.dumps((state, events), protocol=pickle.HIGHEST_PROTOCOL)
        c = cpu()
        pickle.loads(blob)
        d = cpu()
        t_rec, t_dump, t_load = t_rec + b - a, t_dump + c - b, t_load + d - c
    rec.close_rows()
    a = cpu()
    blobs = [pickle.dumps(r, protocol=pickle.HIGHEST_PROTOCOL) for r in flushed]
    b = cpu()
    rows = [pickle.loads(x) for x in blobs]
    c = cpu()
    for r in rows:
        store.append_log(tr.id, r.samples, r.events, r.task_items, r.task_answers,
                         scans=r.scans, plans=r.plans)
    d = cpu()
    n = float(ticks)
    per = 1e3 / n
    print(f"headless study trial, {ticks} ticks ({ticks / 20:.0f} s simulated), "
          f"{len(flushed)} flushes, {sum(map(len, blobs)) / n:.0f} B of rows per tick, "
          f"{len(blob)} B per pickled tick state (the last)")
    print(f"  record (worker; in-process: the front)       {t_rec * per:.3f} ms CPU per tick")
    print(f"  chosen: rows pickled (worker)                {(b - a) * per:.4f} ms")
    print(f"  chosen: rows unpickled + append_log (front)  {(c - b + d - c) * per:.4f} ms")
    print(f"  alternative: state pickled (worker)          {t_dump * per:.4f} ms")
    print(f"  alternative: state unpickled (front)         {t_load * per:.4f} ms"
          f" + record {t_rec * per:.3f} ms")
    print(f"  load average {os.getloadavg()[0]:.2f}")
    store.close()


# ---------------------------------------------------------------------------------- server
def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids = (task / "children").read_text().split()
        out.extend(int(k) for k in kids)
    return out


async def _drive(url: str, sid: str, stop: asyncio.Event) -> int:
    from ocu_server.api.protocol import GoalStatusMessage
    from ocu_server.arena import load_arena
    from ocu_server.client import OcuClient

    route = [(p.x, p.y, p.theta) for p in load_arena("sim_maze").route_poses()]
    goals = 0
    async with await OcuClient.connect(url, sid) as c:
        await c.goal(*route[1 % len(route)])
        nxt = 2
        while not stop.is_set():
            try:
                m = await c.next_message(0.5)
            except TimeoutError:
                continue
            if isinstance(m, GoalStatusMessage) and m.status in ("succeeded", "aborted"):
                await c.goal(*route[nxt % len(route)])
                nxt += 1
                goals += 1
    return goals


def server_run(tree: Path, workers: int, duration: float, warmup: float) -> dict[str, float]:
    from benchmarks.server_process import free_port

    port = free_port()
    tmp = Path(tempfile.mkdtemp())
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.Popen([sys.executable, "-m", "ocu_server.api.serve", "--port", str(port),
                             "--log-level", "warning", "--workers", str(workers), "--no-camera",
                             "--db", str(tmp / "s.sqlite3"), "--token", TOKEN],
                            cwd=tree, env=env, stdout=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    auth = {"Authorization": f"Bearer {TOKEN}"}
    try:
        end = time.monotonic() + 120
        while True:
            try:
                if httpx.get(url + "/api/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                pass
            assert time.monotonic() < end and proc.poll() is None, "server did not start"
            time.sleep(0.2)
        with httpx.Client(base_url=url, timeout=60, headers=auth) as h:
            h.delete("/api/sessions/default")
            h.post("/api/experiment/studies", json=STUDY).raise_for_status()
            h.post("/api/experiment/studies/bench_live/participants", json={"code": "P01"})
            r = h.post("/api/experiment/studies/bench_live/participants/P01/start")
            r.raise_for_status()
            sid = r.json()["session"]

            async def main() -> tuple[float, float, int, int]:
                stop = asyncio.Event()
                task = asyncio.create_task(_drive(url, sid, stop))
                await asyncio.sleep(warmup)
                kids = _children(proc.pid)
                tick0 = h.get(f"/api/sessions/{sid}").json()["tick"]
                f0, w0 = _cpu_s(proc.pid), sum(_cpu_s(k) for k in kids)
                await asyncio.sleep(duration)
                f1, w1 = _cpu_s(proc.pid), sum(_cpu_s(k) for k in kids)
                tick1 = h.get(f"/api/sessions/{sid}").json()["tick"]
                stop.set()
                goals = await task
                return f1 - f0, w1 - w0, tick1 - tick0, goals

            front, work, ticks, goals = asyncio.run(main())
        load = os.getloadavg()[0]
        out = {"front_ms": 1e3 * front / ticks, "worker_ms": 1e3 * work / ticks,
               "ticks": ticks, "load": load, "goals": goals}
        print(f"  {tree.name:>18} workers={workers}: {ticks} ticks, front "
              f"{out['front_ms']:.3f} ms CPU/tick, workers {out['worker_ms']:.3f} ms/tick, "
              f"total {out['front_ms'] + out['worker_ms']:.3f} (load {load:.2f})", flush=True)
        return out
    finally:
        proc.terminate()
        proc.wait(20)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd")  # none (``./dev bench``): headless
    hp = sub.add_parser("headless")
    hp.add_argument("--ticks", type=int, default=4000)
    sp = sub.add_parser("server")
    sp.add_argument("--workers", type=int, default=1)
    sp.add_argument("--duration", type=float, default=20.0)
    sp.add_argument("--warmup", type=float, default=5.0)
    sp.add_argument("--ab", type=Path, default=None, help="another checkout (e.g. main)")
    sp.add_argument("--pairs", type=int, default=2)
    args = ap.parse_args()
    if args.cmd in (None, "headless"):
        headless(getattr(args, "ticks", 4000))
        return 0
    trees = [ROOT] if args.ab is None else [ROOT, args.ab.resolve()]
    res: dict[Path, list[dict[str, float]]] = {t: [] for t in trees}
    for _ in range(args.pairs):
        for t in (trees if args.ab is None else [args.ab.resolve(), ROOT]):
            res[t].append(server_run(t, args.workers, args.duration, args.warmup))
    for t, rows in res.items():
        f = statistics.median(r["front_ms"] for r in rows)
        w = statistics.median(r["worker_ms"] for r in rows)
        print(f"median {t.name:>18} workers={args.workers}: front {f:.3f} ms CPU/tick, "
              f"workers {w:.3f}, total {f + w:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
