"""Tables (Markdown, HTML) and the self-contained HTML report of a :class:`StudyAnalysis`.

Formatting follows APA / the original papers: ``F(df1, df2) = 12.00, p = .023, η²p = .26,
power = .81``; p below .001 as ``p < .001``; values bounded by 1 (p, η², power, r, ε) without
the leading zero; GG-corrected dfs with two decimals and the ANOVA cell marked ``(GG)``;
descriptives as ``mean (SD)`` with one decimal for |values| >= 10, else two.
Significance marks: ``***`` p < .001, ``**`` p < .01, ``*`` p < .05, ``ns`` otherwise.

:func:`write_report` is the CLI-ready entry point (``ocu-sim analyze ... --out DIR``): it writes
``analysis.md``, ``summary.csv``, ``pairwise.csv``, ``analysis.json``, one PNG and SVG plot per
metric under ``plots/`` and ``report.html`` (tables plus the PNG plots as data URIs, so the file
stands alone).
"""

from __future__ import annotations

import base64
import html
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ocu_server.experiment.stats import (
    EffectSize,
    MetricAnalysis,
    RMAnova,
    StudyAnalysis,
    analyze,
    load_records_csv,
)

EFFECT_LABEL = {"np2": "η²p", "ng2": "η²G"}


def sig_mark(p: float) -> str:
    """``***`` p < .001, ``**`` p < .01, ``*`` p < .05, ``ns`` otherwise (or NaN)."""
    if not math.isfinite(p):
        return "ns"
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "ns"


def fmt_unit(x: float, digits: int = 2) -> str:
    """A value bounded by 1 without its leading zero: 0.263 -> ``.26``, -0.5 -> ``-.50``."""
    if not math.isfinite(x):
        return "n/a"
    s = f"{x:.{digits}f}"
    return s.replace("0.", ".", 1) if abs(x) < 1 else s


def fmt_p(p: float) -> str:
    """``p = .023`` / ``p < .001``."""
    if not math.isfinite(p):
        return "p = n/a"
    return "p < .001" if p < 0.001 else f"p = {fmt_unit(p, 3)}"


def fmt_p_cell(p: float) -> str:
    """A p-value in a column headed p: ``.023`` / ``< .001``."""
    return fmt_p(p).removeprefix("p = ").removeprefix("p ")


def fmt_df(df: float) -> str:
    """Whole dfs as integers, corrected ones with two decimals."""
    return str(round(df)) if abs(df - round(df)) < 1e-9 else f"{df:.2f}"


def fmt_stat(x: float) -> str:
    """A test statistic with two decimals, ``n/a`` when undefined."""
    return f"{x:.2f}" if math.isfinite(x) else "n/a"


def fmt_value(x: float, ref: float) -> str:
    """A descriptive value: one decimal if |ref| >= 10, else two."""
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.1f}" if abs(ref) >= 10 else f"{x:.2f}"


def anova_cell(a: RMAnova, effect_size: EffectSize = "np2") -> str:
    """``F(df1, df2) = x, p = y, η²p = z, power = w`` with the reported (GG if corrected) dfs."""
    df1, df2 = a.report_df
    eff = a.np2 if effect_size == "np2" else a.ng2
    s = (f"F({fmt_df(df1)}, {fmt_df(df2)}) = {a.f:.2f}, {fmt_p(a.report_p)}, "
         f"{EFFECT_LABEL[effect_size]} = {fmt_unit(eff)}, power = {fmt_unit(a.report_power)}")
    return s + " (GG)" if a.corrected else s


def mean_sd_cells(m: MetricAnalysis, conditions: Sequence[str] | None = None) -> list[str]:
    """``mean (SD)`` per condition (of ``conditions``, default the metric's own; ``—`` where
    the metric is not compared in a condition, e.g. drive metrics in the baseline)."""
    ref = max((abs(d.mean) for d in m.descriptives if math.isfinite(d.mean)), default=0.0)
    by = {d.condition: d for d in m.descriptives}
    out = []
    for c in (m.conditions if conditions is None else conditions):
        d = by.get(c)
        out.append("—" if d is None else f"{fmt_value(d.mean, ref)} ({fmt_value(d.sd, ref)})")
    return out


def fmt_chi2(x: float) -> str:
    """Mauchly's chi²; ``not estimable`` when W is 0 (singular covariance: chi² = inf)."""
    return f"{x:.2f}" if math.isfinite(x) else "not estimable"


KNOWN_LABELS = {"nasa_tlx": "NASA-TLX", "tlx": "NASA-TLX", "loa_switches": "LOA switches",
                "emics_switches": "EMICS switches"}


def metric_label(metric: str, labels: dict[str, str] | None = None) -> str:
    """Axis/caption label: ``labels[metric]``, the metric table's
    (:mod:`~ocu_server.experiment.metric_labels`, ``completion_time_s`` -> ``Completion
    time``), a known one (``nasa_tlx`` -> ``NASA-TLX``), or the name humanised."""
    from ocu_server.experiment.metric_labels import METRIC_INFO, metric_info

    if labels and metric in labels:
        return labels[metric]
    if metric in METRIC_INFO:
        return METRIC_INFO[metric].label
    if metric in KNOWN_LABELS:
        return KNOWN_LABELS[metric]
    return metric_info(metric).label


@dataclass(frozen=True)
class Table:
    """A titled table of already formatted cells."""

    title: str
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    note: str = ""


def tables(analysis: StudyAnalysis, effect_size: EffectSize = "np2") -> list[Table]:
    """The report's tables: ANOVA + descriptives (the papers' layout), sphericity, pairwise
    comparisons, correlations (when any)."""
    conds = analysis.conditions
    main = []
    spher = []
    pair_rows = []
    for m in analysis.metrics:
        a = m.anova
        main.append((m.metric, str(len(m.participants)),
                     anova_cell(a, effect_size) if a else f"n/a ({m.error})",
                     *mean_sd_cells(m, conds)))
        if a is not None:
            s = a.sphericity
            spher.append((m.metric, fmt_unit(s.w, 3), fmt_chi2(s.chi2), str(s.df), fmt_p_cell(s.p),
                          fmt_unit(s.eps_gg, 3), fmt_unit(s.eps_hf, 3),
                          "GG" if a.corrected else "none"))
        ref = max((abs(d.mean) for d in m.descriptives if math.isfinite(d.mean)), default=0.0)
        for pt in m.pairwise:
            pair_rows.append((m.metric, f"{pt.a} − {pt.b}", fmt_value(pt.mean_diff, ref),
                              fmt_value(pt.se, ref), f"t({fmt_df(pt.df)}) = {fmt_stat(pt.t)}",
                              fmt_p_cell(pt.p),
                              f"[{fmt_value(pt.ci_low, ref)}, {fmt_value(pt.ci_high, ref)}]",
                              fmt_stat(pt.dz), sig_mark(pt.p) if math.isfinite(pt.p) else ""))
    eff = EFFECT_LABEL[effect_size]
    out = [
        Table("Repeated-measures ANOVA", ("Metric", "n", "ANOVA", *conds), tuple(main),
              f"Mean (SD) per condition. {eff}: "
              + ("partial eta squared" if effect_size == "np2" else "generalised eta squared")
              + "; power: observed power (SPSS convention) at α = .05; (GG): "
              "Greenhouse–Geisser corrected because Mauchly's test was significant (p < .05)."),
        Table("Sphericity (Mauchly)", ("Metric", "W", "χ²", "df", "p", "ε GG", "ε HF",
                                       "correction"), tuple(spher),
              ("With two conditions sphericity holds trivially (W = 1, ε = 1). "
               if len(conds) == 2 else "")
              + ("χ² not estimable: W = 0 (the differences between conditions are linearly "
                 "dependent, e.g. a metric constant in a condition)."
                 if any(not math.isfinite(m.anova.sphericity.chi2)
                        for m in analysis.metrics if m.anova is not None) else "")),
        Table("Pairwise comparisons (Fisher LSD, unadjusted paired t-tests)",
              ("Metric", "Pair", "Mean diff.", "SE", "t", "p", "95 % CI", "dz", ""),
              tuple(pair_rows), "*** p < .001, ** p < .01, * p < .05, ns not significant."),
    ]
    if analysis.correlations:
        out.append(Table("Correlations (Pearson, two-tailed)",
                         ("Metrics", "Condition", "n", "r", "p", "95 % CI", ""),
                         tuple((f"{c.a} ~ {c.b}", c.condition or "all", str(c.n),
                                fmt_unit(c.r), fmt_p_cell(c.p),
                                f"[{fmt_unit(c.ci_low)}, {fmt_unit(c.ci_high)}]", sig_mark(c.p))
                               for c in analysis.correlations),
                         "'all' pools every participant × condition cell (not independent)."))
    notes = [*analysis.notes, *(f"{m.metric}: {n}" for m in analysis.metrics for n in m.notes)]
    if notes:
        out.append(Table("Notes", ("Note",), tuple((n,) for n in notes)))
    return out


def _md_escape(s: str) -> str:
    return s.replace("|", "\\|")


def markdown_tables(analysis: StudyAnalysis, effect_size: EffectSize = "np2") -> str:
    """All :func:`tables` as GitHub Markdown."""
    parts: list[str] = []
    for t in tables(analysis, effect_size):
        parts.append(f"### {t.title}\n")
        parts.append("| " + " | ".join(_md_escape(h) for h in t.header) + " |")
        parts.append("|" + "|".join("---" for _ in t.header) + "|")
        parts.extend("| " + " | ".join(_md_escape(c) for c in r) + " |" for r in t.rows)
        if t.note:
            parts.append(f"\n{t.note}")
        parts.append("")
    return "\n".join(parts)


def html_table(t: Table) -> str:
    """One :class:`Table` as an HTML ``<table>`` (escaped)."""
    e = html.escape
    head = "".join(f"<th>{e(h)}</th>" for h in t.header)
    body = "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>" for r in t.rows)
    note = f'<p class="note">{e(t.note)}</p>' if t.note else ""
    return (f"<h2>{e(t.title)}</h2>\n<table><thead><tr>{head}</tr></thead>"
            f"<tbody>{body}</tbody></table>{note}\n")


_CSS = """body{font-family:Helvetica,Arial,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:.5em 0;font-size:.9em}
th,td{padding:.25em .7em;text-align:left}thead th{border-top:2px solid #222;
border-bottom:1px solid #222}tbody tr:last-child td{border-bottom:2px solid #222}
.note{font-size:.8em;color:#555;max-width:900px}.plots{display:flex;flex-wrap:wrap;gap:1em}
figure{margin:0}figcaption{font-size:.85em;text-align:center}img{width:380px}"""


def render_html(analysis: StudyAnalysis, plots: dict[str, bytes | str] | None = None,
                title: str = "Study analysis", effect_size: EffectSize = "np2",
                labels: dict[str, str] | None = None,
                not_plotted: dict[str, str] | None = None) -> str:
    """The HTML report. ``plots`` maps metric -> PNG bytes (embedded as a data URI) or a
    relative file name (linked)."""
    e = html.escape
    parts = [f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
             f"<title>{e(title)}</title><style>{_CSS}</style></head><body>\n"
             f"<h1>{e(title)}</h1>\n<p>Conditions: {e(', '.join(analysis.conditions))}; "
             f"metrics: {e(', '.join(m.metric for m in analysis.metrics))}.</p>\n"]
    ts = tables(analysis, effect_size)
    parts.append(html_table(ts[0]))
    if plots:
        parts.append("<h2>Plots</h2>\n<div class=\"plots\">")
        for m in analysis.metrics:
            src = plots.get(m.metric)
            if src is None:
                continue
            uri = ("data:image/png;base64," + base64.b64encode(src).decode("ascii")
                   if isinstance(src, bytes) else e(src))
            parts.append(f'<figure id="plot-{e(m.metric)}"><img src="{uri}" '
                         f'alt="{e(m.metric)}"><figcaption>{e(metric_label(m.metric, labels))}'
                         "</figcaption></figure>")
        parts.append("</div>\n<p class=\"note\">Violin: distribution; dots: participants "
                     "(dot plots for small counts, bars of the proportion for yes/no "
                     "metrics); black diamonds and error bars: mean ± 1 standard error of the "
                     "mean across participants; brackets: Fisher LSD pairwise tests.</p>")
    if not_plotted:
        parts.append("<p class=\"note\">Not plotted: " + e("; ".join(
            f"{k} ({v})" for k, v in not_plotted.items())) + ".</p>\n")
    parts.extend(html_table(t) for t in ts[1:])
    parts.append("</body></html>\n")
    return "".join(parts)


def write_report(analysis: StudyAnalysis, out_dir: str | Path, *, title: str = "Study analysis",
                 seed: int = 0, formats: Sequence[str] = ("png", "svg"),
                 units: dict[str, str] | None = None, labels: dict[str, str] | None = None,
                 effect_size: EffectSize = "np2") -> dict[str, Path]:
    """Write every output of an analysis into ``out_dir``; returns name -> path.

    ``units``/``labels``: per-metric axis unit and label. Plot jitter is drawn from
    ``numpy.random.default_rng(seed)`` so the files are reproducible.
    """
    import numpy as np

    from ocu_server.experiment.plots import condition_colours, is_constant, save_metric_plot

    out = Path(out_dir)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {
        "markdown": out / "analysis.md", "summary_csv": out / "summary.csv",
        "pairwise_csv": out / "pairwise.csv", "json": out / "analysis.json",
        "html": out / "report.html"}
    paths["markdown"].write_text(f"# {title}\n\n" + analysis.to_markdown(effect_size))
    analysis.to_csv(paths["summary_csv"])
    analysis.pairwise_csv(paths["pairwise_csv"])
    paths["json"].write_text(analysis.to_json() + "\n")
    rng = np.random.default_rng(seed)
    pngs: dict[str, bytes | str] = {}
    colours = condition_colours(analysis.conditions)  # one colour per condition everywhere
    skipped: dict[str, str] = {}
    for m in analysis.metrics:
        if not m.participants:
            skipped[m.metric] = "no complete participants"
            continue
        if is_constant(m):
            v = m.values[0][0] if m.values and m.values[0] else float("nan")
            skipped[m.metric] = f"the same value {v:g} in every trial"
            continue
        files = save_metric_plot(m, out / "plots" / _safe(m.metric), rng=rng, formats=formats,
                                 unit=(units or {}).get(m.metric, ""),
                                 label=(labels or {}).get(m.metric), colours=colours)
        for f in files:
            paths[f"plot_{m.metric}_{f.suffix[1:]}"] = f
            if f.suffix == ".png":
                pngs[m.metric] = f.read_bytes()
    paths["html"].write_text(render_html(analysis, pngs, title, effect_size, labels, skipped))
    return paths


def analyze_to_dir(source: Any, out_dir: str | Path, *, metrics: Sequence[str] | None = None,
                   conditions: Sequence[str] | None = None,
                   correlations: Sequence[tuple[str, str]] = (), seed: int = 0,
                   title: str = "Study analysis", units: dict[str, str] | None = None,
                   labels: dict[str, str] | None = None,
                   metric_conditions: dict[str, Sequence[str]] | None = None
                   ) -> tuple[StudyAnalysis, dict[str, Path]]:
    """One call for ``ocu-sim analyze``: ``source`` is a long CSV path, a record list or a
    long DataFrame; runs :func:`analyze` (``metric_conditions``: see there) and
    :func:`write_report`."""
    data = load_records_csv(source) if isinstance(source, str | Path) else source
    analysis = analyze(data, metrics, conditions, correlations=correlations,
                       metric_conditions=metric_conditions)
    return analysis, write_report(analysis, out_dir, title=title, seed=seed, units=units,
                                  labels=labels)


def _safe(name: str) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name) or "metric"
