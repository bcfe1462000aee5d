"""Stored results of a study database keyed by natural keys, for comparing runs.

Every row of the trial tables, with each trial id replaced by (participant, order_index,
attempt) and the bookkeeping that legitimately differs between runs left out (row ids, wall
clock ``*_at`` stamps, the owner/heartbeat columns, the study name)."""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any

Rows = dict[str, list[tuple[Any, ...]]]

_TABLES = (
    ("samples", "*", "tick"),
    ("events", "*", "seq"),
    ("task_items", "*", "prompt_id, item_index"),
    ("task_answers", "prompt_id, item_index, t, response, answer_json, correct", "id"),
    ("questionnaires", "kind, answers_json, raw, weighted", "id"),
)


def stored_rows(db: Path) -> Rows:
    c = sqlite3.connect(db)
    try:
        key = {r[0]: (r[1], r[2], r[3]) for r in c.execute(
            "SELECT t.id, p.code, t.order_index, t.attempt FROM trials t "
            "JOIN participants p ON p.id = t.participant_id")}
        out: Rows = {"trials": sorted(
            (key[r[0]], *r[1:]) for r in c.execute(
                "SELECT id, kind, condition, status, simulated, seed, arena, config_json, "
                "placements_json, passed, end_reason, sim_time_s FROM trials"))}
        for table, cols, order in _TABLES:
            rows: list[tuple[Any, ...]] = []
            for tid, k in sorted(key.items(), key=lambda kv: kv[1]):
                for r in c.execute(f"SELECT {cols} FROM {table} WHERE trial_id = ? "
                                   f"ORDER BY {order}", (tid,)):
                    rows.append((k, *(r[1:] if cols == "*" else r)))
            out[table] = rows
        return out
    finally:
        c.close()
