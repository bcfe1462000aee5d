"""``ocu-sim replicate``: run a shipped study with simulated participants and set the seed
study's published results beside the simulated ones, metric by metric.

It is a check, not a target: no operator parameter is fitted to the published values (see
``docs/operators.md``), and the report says plainly which published directions do not hold.

Per metric of the published table (``ocu_server/experiment/examples/<name>_published.yaml``):
the published and simulated mean (SD) per condition, the simulated repeated-measures ANOVA
(Greenhouse-Geisser corrected when sphericity is violated), and for every pair of conditions
the published direction (the order of the published means), the simulated mean difference with
its Fisher LSD p, and whether the direction holds. Files: ``replication.md`` (the report),
``replication.json`` (the same as data), plus the study database when ``--db`` is given.

The study runs through :func:`~ocu_server.experiment.batch.run_batch` and therefore through any
:class:`~ocu_server.experiment.executor.Executor` (local processes by default; a cluster engine
plugs in through the same interface).
"""

from __future__ import annotations

import itertools
import json
import math
import tempfile
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ocu_server.experiment.batch import BatchProgress, run_batch
from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.executor import Executor
from ocu_server.experiment.metrics import (
    METRIC_DEFINITIONS,
    analysis_records,
    study_metrics,
    tlx_note,
)
from ocu_server.experiment.report import fmt_df, fmt_p, fmt_p_cell, fmt_stat, fmt_unit, fmt_value
from ocu_server.experiment.simulated import TlxMode
from ocu_server.experiment.stats import MetricAnalysis, StatsError, analyze
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import StudyDefinition, load_study

__all__ = ["PublishedStat", "PublishedTable", "Replication", "load_published",
           "replicate", "resolve_study", "shipped_studies"]

_EXAMPLES = "experiment/examples"


class PublishedStat(BaseModel):
    """One published cell: mean and, where published, SD (the metric's unit)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    mean: float
    sd: float | None = Field(default=None, ge=0.0)


class PublishedTable(BaseModel):
    """The published results of a study (``<name>_published.yaml``)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    study: str
    source: str = Field(min_length=1, description="the citation")
    participants: int = Field(ge=1)
    significance: str = ""
    metrics: dict[str, dict[str, PublishedStat]] = Field(min_length=1)


def shipped_studies() -> list[str]:
    """Names of the shipped studies that have a published table (``experiment1``, ...)."""
    root = resources.files("ocu_server").joinpath(_EXAMPLES)
    return sorted(p.name.removesuffix("_published.yaml") for p in root.iterdir()
                  if p.name.endswith("_published.yaml"))


def resolve_study(name_or_path: str, published: str | None = None
                  ) -> tuple[StudyDefinition, PublishedTable, Path, Path]:
    """A shipped study name (``experiment1``) or a study YAML path, and its published table
    (``published``, else ``<stem>_published.yaml`` beside it)."""
    p = Path(name_or_path).expanduser()
    if not p.suffix and not p.exists():
        root = Path(str(resources.files("ocu_server").joinpath(_EXAMPLES)))
        p = root / f"{name_or_path}.yaml"
        if not p.is_file():
            raise StudyError("bad_study", f"unknown study {name_or_path!r}; shipped: "
                             f"{', '.join(shipped_studies()) or 'none'} (or give a YAML path)")
    pub = Path(published).expanduser() if published else p.with_name(f"{p.stem}_published.yaml")
    if not pub.is_file():
        raise StudyError("bad_study", f"no published table for {p.name}: {pub} does not exist "
                         "(give one with --published)")
    return load_study(p), load_published(pub), p, pub


def load_published(path: str | Path) -> PublishedTable:
    """Read and validate a published table; problems are one-line ``StudyError``s."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
        return PublishedTable.model_validate(doc)
    except OSError as exc:
        raise StudyError("bad_study", f"{p}: cannot read: {exc.strerror or exc}") from exc
    except yaml.YAMLError as exc:
        raise StudyError("bad_study", f"{p}: not valid YAML: {' '.join(str(exc).split())}"
                         ) from exc
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top)"
        raise StudyError("bad_study", f"{p}: {loc}: {err['msg']}") from exc


@dataclass
class PairCheck:
    """One pair of conditions of one metric: the published vs the simulated direction."""

    a: str
    b: str
    published_diff: float
    simulated_diff: float | None
    p: float | None
    holds: bool | None  # None: no simulated value

    @property
    def published_dir(self) -> str:
        return _dir(self.published_diff)

    @property
    def simulated_dir(self) -> str:
        return "?" if self.simulated_diff is None else _dir(self.simulated_diff)


@dataclass
class MetricCheck:
    """One metric: published and simulated cells, the simulated ANOVA, the pair checks."""

    metric: str
    unit: str
    definition: str
    published: dict[str, dict[str, float | None]]
    simulated: dict[str, dict[str, float | None]]
    anova: dict[str, Any] | None
    pairs: list[PairCheck] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


@dataclass
class Replication:
    """A replication report (see the module docstring)."""

    study: str
    source: str
    participants: int
    published_participants: int
    seed: int
    wall_s: float
    trials: int
    metrics: list[MetricCheck]
    notes: list[str]
    significance: str = ""
    cpu_s: float | None = None  # CPU of the participant jobs (None: report from an existing db)

    @property
    def checks(self) -> list[PairCheck]:
        return [pc for m in self.metrics for pc in m.pairs if pc.holds is not None]

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for m_out, m in zip(out["metrics"], self.metrics, strict=True):
            for p_out, pc in zip(m_out["pairs"], m.pairs, strict=True):
                p_out.update(published_dir=pc.published_dir, simulated_dir=pc.simulated_dir)
        held = self.checks
        out["summary"] = {"directions_checked": len(held),
                          "directions_hold": sum(1 for pc in held if pc.holds)}
        cleaned: dict[str, Any] = _clean(out)
        return cleaned

    def markdown(self) -> str:
        return format_markdown(self)


def _dir(d: float) -> str:
    return ">" if d > 0 else "<" if d < 0 else "="


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _simulated_cells(records: Sequence[dict[str, Any]], metric: str,
                     conditions: Sequence[str]) -> dict[str, dict[str, float | None]]:
    out: dict[str, dict[str, float | None]] = {}
    for c in conditions:
        vals = [float(r["value"]) for r in records if r["metric"] == metric
                and r["condition"] == c]
        n = len(vals)
        mean = sum(vals) / n if n else None
        sd = (math.sqrt(sum((v - mean) ** 2 for v in vals) / (n - 1))
              if n > 1 and mean is not None else None)
        out[c] = {"n": float(n), "mean": mean, "sd": sd}
    return out


def _anova_dict(ma: MetricAnalysis) -> dict[str, Any] | None:
    a = ma.anova
    if a is None:
        return None
    df1, df2 = a.report_df
    return {"f": a.f, "df1": df1, "df2": df2, "p": a.report_p, "np2": a.np2,
            "corrected": a.corrected, "n": a.n}


def check_metric(metric: str, published: dict[str, PublishedStat],
                 records: Sequence[dict[str, Any]], design_conditions: Sequence[str]
                 ) -> MetricCheck:
    """Compare one metric (simulated records vs the published cells)."""
    unit, definition = METRIC_DEFINITIONS.get(metric, ("", "(not a per-trial metric)"))
    conds = [c for c in (*design_conditions, "baseline") if c in published]
    sim = _simulated_cells(records, metric, conds)
    pub = {c: {"mean": s.mean, "sd": s.sd} for c, s in published.items()}
    mc = MetricCheck(metric, unit, definition, pub, sim, None)
    in_design = [c for c in design_conditions
                 if any(r["metric"] == metric and r["condition"] == c for r in records)]
    lsd: dict[tuple[str, str], tuple[float, float]] = {}
    if len(in_design) >= 2:
        try:
            ma = analyze([r for r in records if r["condition"] in in_design], [metric],
                         in_design).metric(metric)
            mc.anova = _anova_dict(ma)
            lsd = {(pt.a, pt.b): (pt.mean_diff, pt.p) for pt in ma.pairwise}
            mc.notes.extend(ma.notes)
            if ma.error:
                mc.notes.append(f"ANOVA undefined: {ma.error}")
        except (StatsError, ArithmeticError) as exc:  # e.g. too few participants
            mc.notes.append(f"no ANOVA: {exc or type(exc).__name__}")
    pub_conds = [c for c in design_conditions if c in published]
    for a, b in itertools.combinations(pub_conds, 2):
        d_pub = published[a].mean - published[b].mean
        ma_, mb_ = sim[a]["mean"], sim[b]["mean"]
        d_sim = None if ma_ is None or mb_ is None else ma_ - mb_
        p = None
        if (a, b) in lsd:
            p = lsd[(a, b)][1]
        elif (b, a) in lsd:
            p = lsd[(b, a)][1]
        holds = None if d_sim is None else (_dir(d_sim) == _dir(d_pub))
        mc.pairs.append(PairCheck(a, b, d_pub, d_sim, p, holds))
    if "baseline" in published:
        mc.notes.append("baseline (the task alone) is compared by its mean only; the ANOVA "
                        "is over the driving conditions")
    return mc


def replicate(study: str, participants: int, *, seed: int | None = None, workers: int = 1,
              out: str | Path, db: str | Path | None = None, published: str | None = None,
              executor: Executor | None = None, tlx: TlxMode = "model",
              operator: str = "human", progress: bool = True, run: bool = True) -> Replication:
    """Run ``study`` (a shipped name or a YAML path) with ``participants`` simulated people
    into ``db`` (a temporary database when None), write the report into ``out``. With ``run``
    False nothing is run: the report is made from what ``db`` already holds (participants
    with every condition completed)."""
    definition, table, _, _ = resolve_study(study, published)
    if seed is not None:
        definition = definition.model_copy(update={"seed": int(seed)})
    out_dir = Path(out).expanduser()
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    if not run and db is None:
        raise StudyError("bad_batch", "a report without a run needs --db")
    with tempfile.TemporaryDirectory(prefix="ocu-replicate-") as tmp:
        db_path = Path(db).expanduser() if db is not None else Path(tmp) / "study.sqlite3"
        cpu_s: float | None = None
        if run:
            bar = BatchProgress(0, participants, "replicate") if progress else None
            try:
                cpu_s = run_batch(db_path, definition, participants, workers=workers,
                                  executor=executor, operator=operator, progress=bar,
                                  tlx=tlx).cpu_s
            finally:
                if bar is not None:
                    bar.close()
        with Store(db_path) as store:
            rows = study_metrics(store, definition.name)
            if not run:  # the seed the stored study ran with
                definition = definition.model_copy(
                    update={"seed": store.get_study(definition.name).definition.seed})
    design = [c.name for c in definition.conditions]
    complete = _complete_participants(rows, design)
    rows = [r for r in rows if r["participant"] in complete]
    records = analysis_records(rows)
    checks = [check_metric(m, cells, records, design) for m, cells in table.metrics.items()]
    notes = [tlx_note(rows)]
    if table.significance:
        notes.append(table.significance)
    if len(complete) < participants:
        notes.insert(0, f"only {len(complete)} of {participants} participants completed every "
                        "condition; the report uses those")
    n_trials = sum(1 for r in rows if r["status"] in ("completed", "aborted"))
    rep = Replication(study=definition.name, source=table.source, participants=len(complete),
                      published_participants=table.participants, seed=definition.seed,
                      wall_s=time.monotonic() - t0, trials=n_trials, metrics=checks,
                      notes=notes, significance=table.significance, cpu_s=cpu_s)
    (out_dir / "replication.md").write_text(rep.markdown(), encoding="utf-8")
    (out_dir / "replication.json").write_text(json.dumps(rep.to_dict(), indent=1) + "\n",
                                              encoding="utf-8")
    return rep


def _complete_participants(rows: Sequence[dict[str, Any]], design: Sequence[str]) -> set[str]:
    """Participants with a completed trial in every design condition."""
    done: dict[str, set[str]] = {}
    for r in rows:
        if r["status"] == "completed":
            done.setdefault(r["participant"], set()).add(r["condition"])
    return {p for p, conds in done.items() if set(design) <= conds}


def _cell(c: dict[str, float | None] | None) -> str:
    if c is None or c.get("mean") is None:
        return "–"
    mean = float(c["mean"] or 0.0)
    ref = mean
    sd = c.get("sd")
    return fmt_value(mean, ref) + ("" if sd is None else f" ({fmt_value(float(sd), ref)})")


def format_markdown(rep: Replication) -> str:
    """The report as Markdown (what ``replicate`` prints and writes)."""
    held = rep.checks
    n_ok = sum(1 for pc in held if pc.holds)
    lines = [f"# Replication of {rep.study}", "",
             f"Published: {rep.source} (n = {rep.published_participants}).",
             f"Simulated: {rep.participants} participants, seed {rep.seed}, {rep.trials} trials, "
             + (f"{rep.wall_s:.0f} s wall, {rep.cpu_s:.0f} s CPU." if rep.cpu_s is not None
                else "report from an existing database (no run)."), "",
             "A check, not a target: no operator parameter was set from these published values "
             "(docs/operators.md). A direction *holds* when the simulated mean difference has "
             "the sign of the published one; p is the simulated Fisher LSD test.", "",
             f"**{n_ok} of {len(held)} published directions hold.**", ""]
    failed = [(m.metric, pc) for m in rep.metrics for pc in m.pairs if pc.holds is False]
    if failed:
        lines.append("Do not hold: " + "; ".join(
            f"{metric} {pc.a} {pc.published_dir} {pc.b} (simulated {pc.a} {pc.simulated_dir} "
            f"{pc.b})" for metric, pc in failed) + ".")
        lines.append("")
    lines.extend(f"Note: {n}" for n in rep.notes)
    for m in rep.metrics:
        lines += ["", f"## {m.metric} ({m.unit})", "", f"Definition: {m.definition}.", "",
                  "| condition | published mean (SD) | simulated mean (SD) | n |",
                  "|---|---|---|---|"]
        for c in m.published:
            s = m.simulated.get(c)
            n = "–" if s is None else str(round(s.get("n") or 0))
            lines.append(f"| {c} | {_cell(m.published.get(c))} | {_cell(s)} | {n} |")
        a = m.anova
        if a is not None:
            lines += ["", f"Simulated ANOVA: F({fmt_df(a['df1'])}, {fmt_df(a['df2'])}) = "
                      f"{fmt_stat(a['f'])}, {fmt_p(a['p'])}, η²p = "
                      f"{fmt_unit(a['np2'])}{' (GG)' if a['corrected'] else ''}."]
        if m.pairs:
            lines += ["", "| pair | published | simulated (diff) | LSD p | holds |",
                      "|---|---|---|---|---|"]
            for pc in m.pairs:
                diff = "–" if pc.simulated_diff is None else f"{pc.simulated_diff:+.3g}"
                p = "–" if pc.p is None or not math.isfinite(pc.p) else fmt_p_cell(pc.p)
                holds = "–" if pc.holds is None else "yes" if pc.holds else "**no**"
                lines.append(f"| {pc.a} vs {pc.b} | {pc.a} {pc.published_dir} {pc.b} | "
                             f"{pc.a} {pc.simulated_dir} {pc.b} ({diff}) | {p} | {holds} |")
        lines.extend(f"\n_{n}_" for n in m.notes)
    return "\n".join(lines) + "\n"
