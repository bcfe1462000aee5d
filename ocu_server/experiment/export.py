"""Export a study for analysis: one file per table, CSV always, Parquet with pyarrow.

Files (all carry ``participant``, ``condition`` and ``trial_id`` where per trial):
``metrics`` (tidy long: participant, condition, kind, trial_id, status, metric, value),
``tasks`` (one row per secondary-task prompt with its scores), ``trials``, ``events``
(data as JSON text), ``samples`` (the time series), ``task_items``, ``task_answers``,
``tlx`` (long: one row per scale with rating and weight, plus raw/weighted rows),
``metric_definitions`` (metric, unit, formula: :data:`~ocu_server.experiment.metrics.
METRIC_DEFINITIONS`, the one place the formulas are kept).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.metrics import (
    METRIC_DEFINITIONS,
    MetricsConfig,
    study_metrics,
    tidy_rows,
)
from ocu_server.experiment.store import SAMPLE_COLUMNS, Store, TrialRecord

__all__ = ["EXPORT_TABLES", "export_study"]

ExportFormat = Literal["csv", "parquet"]
EXPORT_TABLES = ("metrics", "tasks", "trials", "events", "samples", "task_items",
                 "task_answers", "tlx", "metric_definitions")
_ID = ("participant", "condition", "kind", "trial_id")


def _ids(tr: TrialRecord) -> tuple[Any, ...]:
    return (tr.participant, tr.condition, tr.kind, tr.id)


def _tables(store: Store, study: str, trials: Sequence[TrialRecord],
            config: MetricsConfig | None) -> Iterable[tuple[str, list[str],
                                                            Iterable[Sequence[Any]]]]:
    metrics = study_metrics(store, study, config)
    tidy = tidy_rows(metrics)
    mcols = ["participant", "condition", "kind", "trial_id", "status", "metric", "value"]
    yield "metrics", mcols, ([r[c] for c in mcols] for r in tidy)
    tcols = ["prompt_id", "task", "t_start", "time_s", "errors", "missed",
             "victim_position_error_m", "hazard_position_error_m", "path_error_m",
             "victim_label_errors", "hazard_label_errors"]
    yield "tasks", [*_ID, *tcols], (
        [m["participant"], m["condition"], m["kind"], m["trial_id"], t["prompt_id"], t["kind"],
         *(t.get(c) for c in tcols[2:])] for m in metrics for t in m["tasks"])
    trcols = ["participant", "trial_id", "kind", "condition", "order_index", "attempt",
              "status", "simulated", "seed", "arena", "passed", "end_reason", "sim_time_s",
              "started_at", "ended_at"]
    yield "trials", [*trcols, "placements_json"], (
        [*(getattr(t, "id" if c == "trial_id" else c) for c in trcols),
         None if t.placements is None else json.dumps(t.placements)] for t in trials)
    by_id = {t.id: t for t in trials}
    ids = tuple(by_id)
    marks = ",".join("?" * len(ids)) or "NULL"
    c = store.conn

    def rows(sql: str) -> Iterable[Sequence[Any]]:
        for r in c.execute(sql, ids):
            yield (*_ids(by_id[r[0]]), *r[1:])

    yield "events", [*_ID, "seq", "t", "type", "data_json"], rows(
        f"SELECT trial_id, seq, t, type, data_json FROM events WHERE trial_id IN ({marks}) "
        "ORDER BY trial_id, seq")
    yield "samples", [*_ID, *SAMPLE_COLUMNS], rows(
        f"SELECT trial_id, {', '.join(SAMPLE_COLUMNS)} FROM samples WHERE trial_id IN "
        f"({marks}) ORDER BY trial_id, tick")
    yield "task_items", [*_ID, "prompt_id", "task", "item_index", "t_prompt", "region",
                         "truth", "content_json"], rows(
        f"SELECT trial_id, prompt_id, kind, item_index, t_prompt, region, truth, content_json "
        f"FROM task_items WHERE trial_id IN ({marks}) ORDER BY trial_id, t_prompt, item_index")
    yield "task_answers", [*_ID, "prompt_id", "item_index", "t", "response", "correct",
                           "answer_json"], rows(
        f"SELECT trial_id, prompt_id, item_index, t, response, correct, answer_json FROM "
        f"task_answers WHERE trial_id IN ({marks}) ORDER BY trial_id, id")

    def tlx_rows() -> Iterable[Sequence[Any]]:
        for r in c.execute(f"SELECT trial_id, answers_json, raw, weighted FROM questionnaires "
                           f"WHERE kind = 'tlx' AND trial_id IN ({marks}) ORDER BY trial_id",
                           ids):
            tr = by_id[r[0]]
            ans = json.loads(r[1])
            weights: dict[str, int] = {}
            for p in ans.get("pairs") or []:
                weights[p["choice"]] = weights.get(p["choice"], 0) + 1
            for scale, rating in ans["ratings"].items():
                yield (*_ids(tr), scale, rating,
                       weights.get(scale, 0) if ans.get("pairs") else None)
            yield (*_ids(tr), "raw_tlx", r[2], None)
            yield (*_ids(tr), "weighted_tlx", r[3], None)

    yield "tlx", [*_ID, "scale", "value", "weight"], tlx_rows()
    yield "metric_definitions", ["metric", "unit", "definition"], (
        [name, unit, formula] for name, (unit, formula) in METRIC_DEFINITIONS.items())


def export_study(store: Store, study: str, out_dir: str | Path, fmt: ExportFormat = "csv",
                 config: MetricsConfig | None = None) -> list[Path]:
    """Write every table of :data:`EXPORT_TABLES` to ``out_dir``; returns the files."""
    if fmt not in ("csv", "parquet"):
        raise StudyError("export_format", f"unknown export format {fmt!r} (csv or parquet)")
    pa: Any = None
    pq: Any = None
    if fmt == "parquet":
        try:
            import pyarrow
            import pyarrow.parquet
        except ImportError as exc:
            raise StudyError("export_format", "Parquet export needs pyarrow (pip install "
                             "pyarrow); use --format csv without it") from exc
        pa, pq = pyarrow, pyarrow.parquet
    trials = [t for t in store.list_trials(study) if t.status != "planned"]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    for name, cols, rows in _tables(store, study, trials, config):
        path = out / f"{study}_{name}.{fmt}"
        tmp = path.with_suffix(path.suffix + ".part")
        if fmt == "csv":
            with tmp.open("w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(cols)
                w.writerows(rows)
        else:
            data = list(rows)
            columns = {c: [r[i] for r in data] for i, c in enumerate(cols)}
            pq.write_table(pa.table(columns), tmp)
        tmp.replace(path)  # never a half-written file under the final name
        files.append(path)
    return files
