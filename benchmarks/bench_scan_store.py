"""Recorded scans: bytes per trial-minute in the store, and what recording them costs.

Runs the same simulated trial (sim_maze, MI, the delegating operator, ``SIM_S`` simulated
seconds) once per recording setting and prints, per setting, the scan/plan blob bytes and the
database growth (after a WAL checkpoint, so pages and indexes count) per trial-minute, and the
median ``record()`` time, and the size of the trial's MCAP export and its export time.
``python benchmarks/bench_scan_store.py [SIM_S]`` (default 60).
"""

from __future__ import annotations

import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.session import prepare_trial
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event

SETTINGS: list[tuple[str, dict[str, Any]]] = [
    ("off", {"scans": False, "plans": False}),
    ("plans only", {"scans": False}),
    ("default (every 4th beam, 10 Hz, plans)", {}),
    ("all 1081 beams, 10 Hz", {"scan_beam_step": 1}),
    ("every 4th beam, 5 Hz", {"scan_rate_hz": 5.0}),
]


def _db_bytes(store: Store, path: Path) -> int:
    store.conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    return path.stat().st_size


def run(sim_s: float, recording: dict[str, Any], d: Path, i: int) -> dict[str, float]:
    path = d / f"bench{i}.sqlite3"
    store = Store(path)
    store.create_study(parse_study({"name": "b", "training": None, "arena": "sim_maze",
                                    "localisation": "truth", "trial_time_limit_s": sim_s,
                                    "conditions": [{"name": "MI", "mode": "mi"}],
                                    "recording": recording}))
    store.register_participant("b", "P1")
    tr = store.next_trial("b", "P1")
    assert tr is not None
    before = _db_bytes(store, path)
    run_ = prepare_trial(store, tr.id, simulated=True,
                         recorder_kwargs={"wall_clock": lambda: 0.0})
    op = make_operator("delegating", run_.trial.arena, 0)
    events: list[Event] = list(run_.trial.events)
    cost: list[float] = []
    while not run_.done:
        events = run_.trial.step(op.act(run_.trial.snapshot(), events))
        st = run_.trial.snapshot()
        a = time.perf_counter()
        run_.recorder.record(st, events)
        cost.append(time.perf_counter() - a)
    done = run_.recorder.finish("completed", run_.end_reason)
    minutes = (done.sim_time_s or sim_s) / 60.0
    blobs = store.blob_bytes(tr.id)
    counts = store.counts(tr.id)
    mcap_s = mcap_b = math.nan
    try:
        from ocu_server.experiment.mcap_export import export_trial_mcap

        a = time.perf_counter()
        mcap_b = export_trial_mcap(store, tr.id, d / f"t{i}.mcap").stat().st_size / minutes
        mcap_s = (time.perf_counter() - a) / minutes
    except StudyError:  # no mcap package
        pass
    out = {"minutes": minutes, "mcap_bytes": mcap_b, "mcap_s": mcap_s,
           "scans": counts["scans"], "plans": counts["plans"],
           "scan_blob": blobs["scans"] / minutes, "plan_blob": blobs["plans"] / minutes,
           "db": (_db_bytes(store, path) - before) / minutes,
           "record_us": statistics.median(cost) * 1e6}
    store.close()
    return out


def main(sim_s: float = 60.0) -> None:
    print(f"one {sim_s:.0f} s simulated trial (sim_maze, MI, delegating operator) per setting; "
          "per trial-minute:")
    with tempfile.TemporaryDirectory() as d:
        base = None
        for i, (name, rec) in enumerate(SETTINGS):
            r = run(sim_s, rec, Path(d), i)
            if base is None:
                base = r["db"]
            print(f"  {name:40s} scans {r['scans'] / r['minutes']:5.0f}/min, "
                  f"scan blobs {r['scan_blob'] / 1e3:7.1f} kB, plan blobs "
                  f"{r['plan_blob'] / 1e3:6.1f} kB, database +{r['db'] / 1e3:7.1f} kB "
                  f"({(r['db'] - base) / 1e3:+7.1f} kB vs off); median record() "
                  f"{r['record_us']:.1f} us; MCAP {r['mcap_bytes'] / 1e3:.0f} kB, exported in "
                  f"{r['mcap_s']:.2f} s")


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
