"""Per-trial metrics computed from the recorded LOG (events + samples + task rows), never from
a live Trial, so they can be recomputed for any stored trial.

Times in s (simulated), distances in m. Every metric's formula is in
:data:`METRIC_DEFINITIONS` -- the one place export, analyze and replicate take them from.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ocu_server.experiment.store import Store, TrialLog
from ocu_server.tasks.floor_plan import FloorPlanAnswer, score_floor_plan

__all__ = [
    "COLLISION_PENALTY_S",
    "METRIC_DEFINITIONS",
    "METRIC_NAMES",
    "NEGOTIATION_METRICS",
    "MetricsConfig",
    "analysis_records",
    "conflicts_for_control",
    "format_metrics_table",
    "loa_time_fractions",
    "negotiation_counts",
    "noise_time_s",
    "study_metrics",
    "tidy_rows",
    "tlx_note",
    "trial_metrics",
    "write_metric_definitions",
]

COLLISION_PENALTY_S = 10.0
LOAS = ("stop", "teleoperation", "autonomy", "shared")
INITIATORS = ("operator", "emics", "system")


@dataclass(frozen=True)
class MetricsConfig:
    """``conflict_window_s``: a revert within this long of the other agent's switch is a
    conflict for control (s). ``floor_plan_threshold_m``: mark-to-item match distance (m)."""

    conflict_window_s: float = 5.0
    collision_penalty_s: float = COLLISION_PENALTY_S
    floor_plan_threshold_m: float = 1.0


#: Per-switcher counts of a negotiating switcher (NEMICS; None for the others): negotiations
#: started by the AI (``proposals``) and by the operator, how AI proposals ended (accepted by
#: the operator, refused = countered, timed out = the deadline decided, cancelled by STOP) and
#: how the operator's own offers ended (accepted = the AI conceded or agreed).
NEGOTIATION_METRICS: tuple[str, ...] = (
    "proposals", "proposals_accepted", "proposals_refused", "proposals_timed_out",
    "proposals_cancelled", "operator_offers", "operator_offers_accepted",
    "operator_offers_timed_out")

METRIC_DEFINITIONS: dict[str, tuple[str, str]] = {
    # name: (unit, formula) -- per trial, from its log
    "completed": ("0/1", "1 if a trial_end event with completed = true was logged"),
    "completion_time_s": ("s", "t of the completed trial_end event (missing if not completed)"),
    "duration_s": ("s", "t of the first trial_end event, else the last sample's t"),
    "collisions": ("count", "number of collision events (one per contact episode)"),
    "score_s": ("s", "completion_time_s + collision_penalty_s (10 s) x collisions"),
    "task_count": ("count", "number of secondary-task prompts"),
    "task_time_s": ("s", "mean over the trial's task series of (t of the series' last answer "
                         "- t of its prompt)"),
    "task_errors": ("count/series", "mean over the trial's task series of the wrong answers "
                                    "in the series (mental rotation: wrong cards; floor plan: "
                                    "wrong or missing labels)"),
    "task_missed": ("count/series", "mean over the trial's task series of the items left "
                                    "unanswered"),
    "task_errors_total": ("count", "wrong answers summed over the trial's series"),
    "floor_plan_position_error_m": ("m", "mean over floor-plan series of the victim and hazard "
                                         "mark position errors"),
    "floor_plan_path_error_m": ("m", "mean over floor-plan series of the drawn path's error"),
    **{f"pct_{loa}": ("%", f"100 x time in LOA {loa} / trial time (samples; sample i stands "
                           "for (t[i-1], t[i]])") for loa in LOAS},
    "loa_switches": ("count", "number of loa_changed events (any initiator)"),
    **{f"loa_switches_{i}": ("count", f"number of loa_changed events initiated by {i}")
       for i in INITIATORS},
    "conflicts": ("count", "reverts of the other agent's LOA switch within conflict_window_s "
                           "(5 s): the next LOA change, back to the LOA it left"),
    "conflicts_operator_reverts_emics": ("count", "conflicts where the operator reverted EMICS"),
    "conflicts_emics_reverts_operator": ("count", "conflicts where EMICS reverted the operator"),
    "noise_time_s": ("s", "time with laser noise active on the robot's scan (noise events, "
                          "any source)"),
    "dual_task_time_s": ("s", "time with a secondary task open while a route was driven "
                              "(0 in baseline trials)"),
    "proposals": ("count", "negotiations the switcher started (NEMICS; missing for the others)"),
    "proposals_accepted": ("count", "AI proposals the operator accepted"),
    "proposals_refused": ("count", "AI proposals the operator refused (countered)"),
    "proposals_timed_out": ("count", "AI proposals decided by the deadline"),
    "proposals_cancelled": ("count", "AI proposals cancelled by a STOP"),
    "operator_offers": ("count", "negotiations the operator started (an LOA request)"),
    "operator_offers_accepted": ("count", "operator offers the AI conceded or agreed to"),
    "operator_offers_timed_out": ("count", "operator offers decided by the deadline"),
    "tlx_raw": ("0-100", "raw NASA-TLX: mean of the six ratings (questionnaire; for simulated "
                         "participants the workload model of docs/operators.md, or missing)"),
    "tlx_weighted": ("0-100", "weighted NASA-TLX: ratings weighted by the 15 pairwise choices "
                              "/ 15 (missing without pairs)"),
}
"""Every per-trial metric: (unit, formula). Export writes it as ``metric_definitions``."""

METRIC_NAMES: tuple[str, ...] = tuple(METRIC_DEFINITIONS)


def loa_time_fractions(t: np.ndarray[Any, Any], loa: np.ndarray[Any, Any]) -> dict[str, float]:
    """Percent of time per LOA: sample i (the state after a tick ending at t[i]) stands for the
    interval (t[i-1], t[i]], the first for (0, t[0]]."""
    if len(t) == 0:
        return dict.fromkeys(LOAS, math.nan)
    dt = np.diff(np.concatenate(([0.0], np.asarray(t, dtype=np.float64))))
    total = float(dt.sum())
    return {name: (100.0 * float(dt[loa == name].sum()) / total if total > 0 else math.nan)
            for name in LOAS}


def write_metric_definitions(path: Path, metrics: Sequence[str]) -> Path:
    """A Markdown table of the formulas of ``metrics`` (from :data:`METRIC_DEFINITIONS`)."""
    lines = ["| metric | unit | definition |", "|---|---|---|"]
    for m in metrics:
        unit, formula = METRIC_DEFINITIONS.get(m, ("", "(no definition)"))
        lines.append(f"| {m} | {unit} | {formula} |")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def noise_time_s(events: Sequence[dict[str, Any]], end_t: float | None) -> float:
    """Seconds with laser noise on (any source) from ``noise`` events, up to ``end_t`` (s)."""
    active: set[str] = set()
    total, since = 0.0, 0.0
    for e in events:
        if e["type"] != "noise":
            continue
        was = bool(active)
        if e.get("active"):
            active.add(str(e.get("source")))
        else:
            active.discard(str(e.get("source")))
        if not was and active:
            since = float(e["t"])
        elif was and not active:
            total += float(e["t"]) - since
    if active and end_t is not None:
        total += max(0.0, end_t - since)
    return total


def tlx_note(metrics: Sequence[dict[str, Any]]) -> str:
    """What the TLX values of these trials are: questionnaire answers, modelled (simulated
    participants: the workload model of docs/operators.md), or missing."""
    trials = [m for m in metrics if m.get("kind") not in ("training", "baseline")
              and m.get("status") == "completed"]
    sim = [m for m in trials if m.get("simulated")]
    have = [m for m in trials if m.get("tlx_raw") is not None]
    parts: list[str] = []
    if not have:
        return "NASA-TLX: missing for all trials (no questionnaires)."
    if sim:
        n = sum(1 for m in sim if m.get("tlx_raw") is not None)
        parts.append(f"NASA-TLX of {n} simulated trial(s) is MODELLED from what happened "
                     "(workload model, docs/operators.md), not questionnaire data")
    real = len(have) - sum(1 for m in sim if m.get("tlx_raw") is not None)
    if real:
        parts.append(f"{real} trial(s) have questionnaire answers")
    missing = len(trials) - len(have)
    if missing:
        parts.append(f"missing for {missing} trial(s)")
    return "; ".join(parts) + " (training and baseline trials not counted)."


def conflicts_for_control(changes: Sequence[dict[str, Any]], window_s: float = 5.0
                          ) -> dict[str, int]:
    """Count reverts of the other agent's LOA switch: an ``loa_changed`` by the operator that
    is the very next LOA change after one by EMICS, within ``window_s``, and goes back to the
    LOA EMICS left (and vice versa)."""
    op_rev = em_rev = 0
    for prev, cur in itertools.pairwise(changes):
        if cur["t"] - prev["t"] > window_s + 1e-9:
            continue
        if cur.get("previous") != prev.get("new") or cur.get("new") != prev.get("previous"):
            continue
        pair = (prev.get("initiator"), cur.get("initiator"))
        if pair == ("emics", "operator"):
            op_rev += 1
        elif pair == ("operator", "emics"):
            em_rev += 1
    return {"conflicts": op_rev + em_rev, "conflicts_operator_reverts_emics": op_rev,
            "conflicts_emics_reverts_operator": em_rev}


def _task_metrics(log: TrialLog, cfg: MetricsConfig) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """(aggregates, per-prompt rows)."""
    prompts: dict[str, dict[str, Any]] = {}
    for ev in log.events:
        if ev["type"] == "task_prompt":
            prompts[str(ev["id"])] = {"prompt_id": str(ev["id"]), "kind": ev.get("kind"),
                                      "t_start": ev["t"], "n_items": int(ev.get("n_items", 1)),
                                      "content": ev.get("content"), "t_end": None,
                                      "answers": []}
        elif ev["type"] == "task_answer" and str(ev.get("id")) in prompts:
            prompts[str(ev["id"])]["answers"].append((ev["t"], ev.get("answer") or {}))
    truth: dict[str, dict[int, str]] = {}
    for it in log.task_items:
        if it["truth"] is not None:
            truth.setdefault(it["prompt_id"], {})[int(it["item_index"])] = it["truth"]
    xs, ys, ts = log.samples.get("x"), log.samples.get("y"), log.samples.get("t")
    placements = log.trial.placements or {}
    rows: list[dict[str, Any]] = []
    for p in prompts.values():
        row: dict[str, Any] = {"prompt_id": p["prompt_id"], "kind": p["kind"],
                               "t_start": p["t_start"], "time_s": None, "errors": None,
                               "missed": None}
        if p["kind"] == "mental_rotation" and p["prompt_id"] in truth:
            key = truth[p["prompt_id"]]
            responses: dict[int, str] = {}
            for t, ans in p["answers"]:
                if ans.get("end") is not None:
                    p["t_end"] = t
                    break
                if isinstance(ans.get("responses"), list):
                    responses.update(enumerate(str(r) for r in ans["responses"]))
                elif "item" in ans:
                    responses.setdefault(int(ans["item"]), str(ans.get("response")))
                if len(responses) >= len(key):
                    p["t_end"] = t
                    break
            answered = [i for i in responses if i in key]
            wrong = sum(1 for i in answered if responses[i] != key[i])
            row.update(errors=wrong, missed=len(key) - len(answered))
        elif p["kind"] == "floor_plan":
            final = [(t, a) for t, a in p["answers"] if a.get("end") is None]
            ends = [t for t, a in p["answers"] if a.get("end") is not None]
            if final:
                t_ans, a = final[0]
                p["t_end"] = t_ans
                area = (p["content"] or {}).get("area")
                vic = [v for v in placements.get("victims", []) if area is None
                       or v.get("area") == area]
                haz = [h for h in placements.get("hazards", []) if area is None
                       or h.get("area") == area]
                driven = np.empty((0, 2))
                if xs is not None and ys is not None and ts is not None:
                    m = ts <= p["t_start"] + 1e-9
                    driven = np.column_stack([xs[m], ys[m]])
                sc = score_floor_plan(FloorPlanAnswer.model_validate(a), vic, haz, driven,
                                      cfg.floor_plan_threshold_m)
                row.update(errors=sc.errors, missed=sc.victims.missing + sc.hazards.missing,
                           **{k: v for k, v in sc.to_dict().items() if k != "errors"})
            elif ends:
                p["t_end"] = ends[0]
        elif p["answers"]:
            p["t_end"] = p["answers"][0][0]
        if p["t_end"] is not None:
            row["time_s"] = round(p["t_end"] - p["t_start"], 9)
        rows.append(row)
    times = [r["time_s"] for r in rows if r["time_s"] is not None]
    fp = [r for r in rows if r["kind"] == "floor_plan"]

    def _mean(vals: list[Any]) -> float | None:
        v = [x for x in vals if x is not None]
        return float(np.mean(v)) if v else None

    agg = {"task_count": len(rows), "task_time_s": _mean(times),
           "task_errors": _mean([r["errors"] for r in rows]),
           "task_missed": _mean([r["missed"] for r in rows]),
           "task_errors_total": sum(r["errors"] or 0 for r in rows) if rows else None,
           "floor_plan_position_error_m": _mean(
               [r.get("victim_position_error_m") for r in fp]
               + [r.get("hazard_position_error_m") for r in fp]),
           "floor_plan_path_error_m": _mean([r.get("path_error_m") for r in fp])}
    return agg, rows


def trial_metrics(log: TrialLog, config: MetricsConfig | None = None) -> dict[str, Any]:
    """The metrics of one trial (keys of :data:`METRIC_NAMES`, plus ``tasks``: per prompt).

    completion time = t of the ``trial_end`` event with ``completed`` (None otherwise);
    score = completion time + 10 s per collision; % time per LOA from the samples; switches and
    conflicts from ``loa_changed`` events; TLX from the questionnaire.
    """
    cfg = config or MetricsConfig()
    ev = log.events
    ends = [e for e in ev if e["type"] == "trial_end"]
    done = [e for e in ends if e.get("completed")]
    completion = float(done[0]["t"]) if done else None
    t = log.samples.get("t", np.empty(0))
    duration = float(ends[0]["t"]) if ends else (float(t[-1]) if len(t) else None)
    collisions = sum(1 for e in ev if e["type"] == "collision")
    changes = [e for e in ev if e["type"] == "loa_changed"]
    out: dict[str, Any] = {
        "completed": completion is not None, "completion_time_s": completion,
        "duration_s": duration, "collisions": collisions,
        "score_s": None if completion is None
        else completion + cfg.collision_penalty_s * collisions}
    agg, rows = _task_metrics(log, cfg)
    out.update(agg)
    fr = loa_time_fractions(t, log.samples.get("loa", np.empty(0, dtype=object)))
    out.update({f"pct_{k}": (None if math.isnan(v) else v) for k, v in fr.items()})
    out["loa_switches"] = len(changes)
    for i in INITIATORS:
        out[f"loa_switches_{i}"] = sum(1 for c in changes if c.get("initiator") == i)
    out.update(conflicts_for_control(changes, cfg.conflict_window_s))
    out.update(negotiation_counts(log))
    tlx = log.questionnaires.get("tlx")
    out["noise_time_s"] = noise_time_s(ev, duration)
    if log.trial.kind == "baseline":
        out["dual_task_time_s"] = 0.0
    else:
        end = completion if completion is not None else duration
        out["dual_task_time_s"] = sum(
            max(0.0, min(r["t_start"] + r["time_s"], end if end is not None else math.inf)
                - r["t_start"]) for r in rows if r["time_s"] is not None)
    out["tlx_raw"] = None if tlx is None else tlx["raw"]
    out["tlx_weighted"] = None if tlx is None else tlx["weighted"]
    out["tasks"] = rows
    return out


def negotiation_counts(log: TrialLog) -> dict[str, int | None]:
    """:data:`NEGOTIATION_METRICS` from the ``negotiation`` events (None unless the trial's
    switcher negotiates)."""
    from ocu_server.switching.switchers import REGISTRY

    spec = REGISTRY.get(str((log.trial.config or {}).get("switcher", "")))
    if spec is None or not spec.negotiates:
        return dict.fromkeys(NEGOTIATION_METRICS)
    neg = [e for e in log.events if e["type"] == "negotiation"]
    started = [e for e in neg if e.get("phase") == "started"]
    agreed = [e for e in neg if e.get("phase") == "agreed"]
    ai = [e for e in agreed if e.get("initiator") == "emics"]
    op = [e for e in agreed if e.get("initiator") == "operator"]
    return {
        "proposals": sum(1 for e in started if e.get("initiator") == "emics"),
        "proposals_accepted": sum(1 for e in ai if e.get("outcome") == "accepted"),
        "proposals_refused": sum(1 for e in ai if e.get("outcome") == "refused"),
        "proposals_timed_out": sum(1 for e in ai if e.get("outcome") == "timed_out"),
        "proposals_cancelled": sum(1 for e in neg if e.get("phase") == "cancelled"
                                   and e.get("ai_offer") is not None
                                   and e.get("human_offer") is None),
        "operator_offers": sum(1 for e in started if e.get("initiator") == "operator"),
        "operator_offers_accepted": sum(1 for e in op if e.get("outcome") == "accepted"),
        "operator_offers_timed_out": sum(1 for e in op if e.get("outcome") == "timed_out"),
    }


def study_metrics(store: Store, study: str, config: MetricsConfig | None = None,
                  include_planned: bool = False) -> list[dict[str, Any]]:
    """One dict per recorded trial of a study: identification + :func:`trial_metrics`."""
    out = []
    for tr in store.list_trials(study):
        if tr.status == "planned" and not include_planned:
            continue
        m = trial_metrics(store.load_log(tr.id), config)
        out.append({"trial_id": tr.id, "participant": tr.participant, "kind": tr.kind,
                    "condition": tr.condition, "order_index": tr.order_index,
                    "attempt": tr.attempt, "status": tr.status, "simulated": tr.simulated,
                    **m})
    return out


def tidy_rows(metrics: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Long format: one row per (trial, metric): participant, condition, kind, trial_id,
    status, metric, value (booleans as 0/1, missing as None)."""
    rows = []
    for m in metrics:
        for name in METRIC_NAMES:
            v = m.get(name)
            if isinstance(v, bool):
                v = int(v)
            rows.append({"participant": m["participant"], "condition": m["condition"],
                         "kind": m["kind"], "trial_id": m["trial_id"], "status": m["status"],
                         "metric": name, "value": v})
    return rows


def analysis_records(metrics: Sequence[dict[str, Any]], include_baseline: bool = True
                     ) -> list[dict[str, Any]]:
    """The tidy records a within-subject analysis (``experiment.stats``) wants: completed
    condition trials (and baseline trials as condition ``baseline``), training dropped, one
    trial per (participant, condition) — the last completed attempt."""
    keep: dict[tuple[str, str], dict[str, Any]] = {}
    for m in metrics:
        if m["status"] != "completed" or m["kind"] == "training":
            continue
        if m["kind"] == "baseline" and not include_baseline:
            continue
        key = (m["participant"], m["condition"])
        if key not in keep or m["attempt"] > keep[key]["attempt"]:
            keep[key] = m
    return [r for r in tidy_rows(list(keep.values())) if r["value"] is not None]


_TABLE_COLS: tuple[tuple[str, str, str], ...] = (
    ("participant", "participant", "s"), ("condition", "condition", "s"),
    ("status", "status", "s"), ("completion_time_s", "time_s", ".1f"),
    ("collisions", "coll", "d"), ("score_s", "score_s", ".1f"),
    ("task_time_s", "task_s", ".1f"), ("task_errors", "task_err", ".1f"),
    ("pct_autonomy", "%auto", ".1f"), ("pct_teleoperation", "%teleop", ".1f"),
    ("loa_switches", "switches", "d"), ("loa_switches_operator", "by_op", "d"),
    ("loa_switches_emics", "by_emics", "d"), ("conflicts", "conflicts", "d"),
    ("tlx_raw", "tlx", ".1f"), ("tlx_weighted", "tlx_w", ".1f"))


def format_metrics_table(metrics: Sequence[dict[str, Any]]) -> str:
    """A fixed-width text table (one line per trial; ``-`` for missing values)."""
    head = [h for _, h, _ in _TABLE_COLS]
    body = []
    for m in metrics:
        cells = []
        for key, _, fmt in _TABLE_COLS:
            v = m.get(key)
            cells.append("-" if v is None else (str(v) if fmt == "s" else format(v, fmt)))
        body.append(cells)
    widths = [max(len(r[i]) for r in [head, *body]) for i in range(len(head))]
    lines = ["  ".join(c.rjust(w) if j > 2 else c.ljust(w)
                       for j, (c, w) in enumerate(zip(r, widths, strict=True)))
             for r in [head, *body]]
    return "\n".join(lines)
