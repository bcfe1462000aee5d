"""Golden digests of whole stored studies: every stored row of a small batch, hashed.

``tests/nav_golden.py`` hashes what the robot did tick by tick; this hashes what a batch
*stores*: every row of ``trials`` (natural keys, no ids or wall-clock stamps, see
``tests/batch_rows.py``), ``samples``, ``events``, ``task_items``, ``task_answers``,
``questionnaires`` (the modelled TLX) and the ``scans`` and ``plans`` blobs. Changes to the
per-tick bookkeeping, the recorder, the worker/driver split or the driver's writes must leave
these digests as they are.

Run (from the repository root, the package on the path)::

    python tests/batch_golden.py                  # check (exit 1 on a mismatch)
    python tests/batch_golden.py --write          # record tests/data/batch_golden.json
    python tests/batch_golden.py --case study2    # one case
    python tests/batch_golden.py --add-platform   # this platform's digests beside the others

Digests are per platform like ``nav_golden.py``'s (``golden_platform.py``): a case keeps the
digests of each platform it was recorded on (``variants``); on an unrecorded platform only
the row counts can be compared.

Cases: ``experiment1`` with 2 participants (training on the training arena, the
mental-rotation baseline, HI / MI / RI on sim_maze: 10 trials) run by 2 worker processes, and
``bench`` (bench_batch.py's study: HI / MI / RI, no training or baseline) with 1 participant
run in this process. Each takes a few minutes of CPU, so the suite does not run them; the
stored-rows tests of ``tests/test_batch_executors.py`` do a short version.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sqlite3
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from batch_rows import stored_rows
from golden_platform import fingerprint

from ocu_server.experiment.batch import run_batch
from ocu_server.experiment.executor import ProcessExecutor, SerialExecutor
from ocu_server.experiment.replicate import resolve_study
from ocu_server.experiment.study import StudyDefinition, parse_study

GOLDEN = Path(__file__).resolve().parent / "data" / "batch_golden.json"


def _bench() -> StudyDefinition:
    return parse_study({
        "name": "bench", "arena": "sim_maze", "design": "latin_square", "seed": 1,
        "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                       {"name": "MI", "mode": "mi", "switcher": "fuzzy"},
                       {"name": "RI", "mode": "ri", "switcher": "none"}],
        "training": None, "trial_time_limit_s": 900.0})


def _experiment1() -> StudyDefinition:
    return resolve_study("experiment1")[0].model_copy(update={"seed": 7})


CASES: dict[str, tuple[Callable[[], StudyDefinition], int, int]] = {
    # name: (study, participants, workers)
    "experiment1": (_experiment1, 2, 2),
    "bench": (_bench, 1, 1),
}


def _blob_rows(db: Path) -> dict[str, list[tuple[Any, ...]]]:
    c = sqlite3.connect(db)
    try:
        key = {r[0]: (r[1], r[2], r[3]) for r in c.execute(
            "SELECT t.id, p.code, t.order_index, t.attempt FROM trials t "
            "JOIN participants p ON p.id = t.participant_id")}
        out: dict[str, list[tuple[Any, ...]]] = {}
        for table in ("scans", "plans"):
            rows: list[tuple[Any, ...]] = []
            for tid, k in sorted(key.items(), key=lambda kv: kv[1]):
                for r in c.execute(f"SELECT * FROM {table} WHERE trial_id = ? ORDER BY tick",
                                   (tid,)):
                    rows.append((k, *(bytes(x).hex() if isinstance(x, bytes) else x
                                      for x in r[1:])))
            out[table] = rows
        return out
    finally:
        c.close()


def digest(db: Path) -> dict[str, Any]:
    """Per table: the number of rows and the SHA-256 of their repr."""
    tables = {**stored_rows(db), **_blob_rows(db)}
    return {name: {"rows": len(rows), "sha256": hashlib.sha256(repr(rows).encode()).hexdigest()}
            for name, rows in sorted(tables.items())}


def run_case(name: str) -> dict[str, Any]:
    make, participants, workers = CASES[name]
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / f"{name}.sqlite3"
        ex = ProcessExecutor(workers) if workers > 1 else SerialExecutor()
        try:
            run_batch(db, make(), participants, executor=ex)
        finally:
            ex.close()
        return digest(db)


def _tables(entry: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in entry.items() if k not in ("platform", "variants")}


def _counts(tables: dict[str, Any]) -> dict[str, int]:
    return {k: v["rows"] for k, v in tables.items()}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--write", action="store_true",
                    help="re-record the digests (drops other platforms' digests)")
    ap.add_argument("--add-platform", action="store_true",
                    help="add this platform's digests to cases whose row counts are unchanged")
    ap.add_argument("--case", choices=sorted(CASES), action="append")
    a = ap.parse_args()
    names = a.case or list(CASES)
    golden: dict[str, Any] = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    here = fingerprint()
    bad = 0
    for name in names:
        t0 = time.monotonic()
        got = run_case(name)
        took = time.monotonic() - t0
        if a.write:
            golden[name] = {**got, "platform": here}
            print(f"{name}: recorded ({took:.0f} s)")
            continue
        want = golden.get(name) or {}
        known = [(_tables(want), want.get("platform"))] + [
            (v["tables"], v["platform"]) for v in want.get("variants", [])]
        if any(t == got for t, _ in known):
            print(f"{name}: identical ({took:.0f} s)")
            continue
        if want and _counts(_tables(want)) == _counts(got) and all(p != here for _, p in known):
            print(f"{name}: unknown platform, same row counts ({took:.0f} s)")
            if a.add_platform:
                want["variants"] = [*want.get("variants", []),
                                    {"platform": here, "tables": got}]
                print(f"{name}: this platform's digests added")
            else:
                bad += 1
            continue
        bad += 1
        print(f"{name}: DIFFERENT ({took:.0f} s)")
        for table in sorted(set(got) | set(_tables(want))):
            w, g = want.get(table), got.get(table)
            if w != g:
                print(f"  {table}: want {w}, got {g}")
    if a.write or a.add_platform:
        GOLDEN.parent.mkdir(parents=True, exist_ok=True)
        GOLDEN.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
