"""SIGKILL mid-trial: the database stays intact, the trial becomes ``incomplete`` on reopen and
the samples reach to within the last second before the kill."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from ocu_server.experiment.store import Store

CHILD = textwrap.dedent("""
    import sys, time
    from ocu_server.experiment.store import Store
    from ocu_server.experiment.study import parse_study
    from ocu_server.experiment.session import prepare_trial
    from ocu_server.trial.runner import make_operator

    store = Store(sys.argv[1])
    store.create_study(parse_study({"name": "crash", "arena": "training", "training": None,
                                    "localisation": "truth",
                                    "conditions": [{"name": "HI", "mode": "hi"}]}))
    store.register_participant("crash", "P1")
    tr = store.next_trial("crash", "P1")
    run = prepare_trial(store, tr.id, simulated=False)
    op = make_operator("waypoints", run.trial.arena, 0)
    print("trial", tr.id, flush=True)
    events = []
    wall0 = time.monotonic()
    while not run.trial.ended:
        events = run.trial.step(op.act(run.trial.snapshot(), events))
        run.recorder.record(run.trial.snapshot(), events)
        print("t", run.trial.t, flush=True)
        lag = wall0 + run.trial.t - time.monotonic()   # real time, like the server
        if lag > 0:
            time.sleep(lag)
""")


def test_sigkill_mid_trial(tmp_path: Path) -> None:
    db = tmp_path / "crash.sqlite3"
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen([sys.executable, str(script), str(db)], stdout=subprocess.PIPE,
                            text=True, env=env)
    assert proc.stdout is not None
    trial_id = None
    last_t = 0.0
    deadline = time.monotonic() + 60.0
    started = False
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        key, value = line.split()[:2]
        if key == "trial":
            trial_id = int(value)
            started = True
        elif key == "t":
            last_t = float(value)
            # 2.5 s simulated (~2.5 s of wall in the child's real-time loop): counted in
            # simulated time, since the child's first ticks can take seconds of wall time on a
            # loaded machine (loading or compiling the numba kernels).
            if started and last_t >= 2.5:
                break
    proc.send_signal(signal.SIGKILL)
    rest, _ = proc.communicate(timeout=10)
    for line in rest.splitlines():  # what the child printed before it died
        if line.startswith("t "):
            last_t = float(line.split()[1])
    assert proc.returncode == -signal.SIGKILL
    assert trial_id is not None and last_t >= 2.0

    store = Store(db)
    assert store.integrity_check() == "ok"
    assert store.recovered == [trial_id]
    tr = store.get_trial(trial_id)
    assert tr.status == "incomplete"
    log = store.load_log(trial_id)
    t = log.samples["t"]
    print(f"killed at t={last_t:.2f} s simulated; last stored sample t={t[-1]:.2f} s")
    assert len(t) > 0 and t[-1] >= last_t - 1.0 - 1e-6  # at most the last second lost
    assert np.all(np.diff(t) > 0) and np.all(np.diff(t) <= 0.05 + 1e-9)  # no holes
    assert any(e["type"] == "goal_status" for e in log.events)
    # Reopening again changes nothing more.
    store.close()
    again = Store(db)
    assert again.recovered == [] and again.get_trial(trial_id).status == "incomplete"
