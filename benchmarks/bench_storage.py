"""Storage throughput: TrialRecorder flushes (20 samples + a few events per commit, i.e. one
commit per simulated second at 20 Hz) and bulk sample inserts; prints medians."""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from pathlib import Path

from ocu_server.experiment.recorder import TrialRecorder
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import parse_study
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.trial.types import Event, TrialState


def _state(tick: int) -> TrialState:
    t = tick * 0.05
    p = Pose2D(0.01 * tick, 0.0, 0.0)
    return TrialState(tick=tick, t=t, pose=p, pose_estimate=p, velocity=Twist2D(0.2, 0.0),
                      cmd=Twist2D(0.2, 0.0), expert_cmd=Twist2D(0.21, 0.0), loa="autonomy",
                      mode="mi", goal=None, goal_status="active", path=None, path_version=0,
                      scan=None, error=0.01, error_ema=0.02, switcher=None, collisions=0,
                      in_contact=False, active_regions=("laser_noise",), noise_active=True,
                      comms=None, route_index=1, completed=False)


def main(n_ticks: int = 20 * 600) -> None:
    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d) / "bench.sqlite3")
        store.create_study(parse_study({"name": "b", "training": None,
                                        "conditions": [{"name": "MI", "mode": "mi"}]}))
        store.register_participant("b", "P1")
        tr = store.next_trial("b", "P1")
        assert tr is not None
        store.start_trial(tr.id, seed=0)
        rec = TrialRecorder(store, tr.id, wall_clock=lambda: 0.0)  # commit on sim time only
        states = [_state(k) for k in range(1, n_ticks + 1)]
        record_cost: list[float] = []
        flush_cost: list[float] = []
        t0 = time.perf_counter()
        for k, st in enumerate(states):
            evs = [Event(st.t, "noise", {"active": True})] if k % 40 == 0 else []
            a = time.perf_counter()
            flushed = rec.record(st, evs)
            (flush_cost if flushed else record_cost).append(time.perf_counter() - a)
        total = time.perf_counter() - t0
        rec.finish("completed")
        print(f"recorder: {n_ticks} ticks ({n_ticks / 20:.0f} s simulated) in {total:.3f} s "
              f"-> {n_ticks / total:,.0f} samples/s "
              f"({n_ticks / 20 / total:,.0f}x real time at 20 Hz)")
        print(f"  median record() without commit: {statistics.median(record_cost) * 1e6:.1f} us;"
              f" median commit of 1 s (20 samples): {statistics.median(flush_cost) * 1e3:.2f} ms")
        # Bulk: one transaction of many samples (a batch import).
        store.register_participant("b", "P2")
        tr2 = store.next_trial("b", "P2")
        assert tr2 is not None
        store.start_trial(tr2.id, seed=0)
        from ocu_server.experiment.recorder import sample_row
        rows = [sample_row(s) for s in states]
        a = time.perf_counter()
        store.append_log(tr2.id, rows, [])
        bulk = time.perf_counter() - a
        print(f"bulk append_log: {len(rows)} samples in {bulk * 1e3:.1f} ms -> "
              f"{len(rows) / bulk:,.0f} samples/s")
        a = time.perf_counter()
        log = store.load_log(tr.id)
        print(f"load_log: {len(log.samples['t'])} samples in "
              f"{(time.perf_counter() - a) * 1e3:.1f} ms")
        size = (Path(d) / "bench.sqlite3").stat().st_size
        wal = Path(d) / "bench.sqlite3-wal"
        print(f"db size {size / 1e6:.2f} MB (+ wal {wal.stat().st_size / 1e6:.2f} MB) for "
              f"{2 * n_ticks} samples")
        store.close()


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20 * 600)
