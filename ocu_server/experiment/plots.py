"""Per-metric plots in the style of the original papers (matplotlib, Agg, no display).

Each condition gets a violin (kernel density of the participants' values), the individual
data points (horizontally jittered with a ``numpy.random.Generator`` passed in, so files are
reproducible), and the mean with standard-error bars; brackets above the data carry the Fisher
LSD pairwise results (``***``, ``**``, ``*``, ``ns``). The figure uses matplotlib's object API
(``Figure`` + Agg canvas), never pyplot's global state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ocu_server.experiment.report import fmt_df, fmt_p, metric_label, sig_mark
from ocu_server.experiment.stats import MetricAnalysis

# Okabe–Ito colour-blind-safe palette.
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#56B4E9", "#D55E00", "#F0E442")
JITTER = 0.09  # half-width of the uniform horizontal jitter, in category units


def _bracket_levels(pairs: Sequence[tuple[int, int]]) -> list[int]:
    """Stack level of each bracket: shortest spans lowest; brackets on one level never touch."""
    order = sorted(range(len(pairs)), key=lambda q: (pairs[q][1] - pairs[q][0], pairs[q][0]))
    levels = [0] * len(pairs)
    taken: list[list[tuple[int, int]]] = []
    for q in order:
        a, b = pairs[q]
        lvl = 0
        while lvl < len(taken) and any(a <= y and x <= b for x, y in taken[lvl]):
            lvl += 1
        if lvl == len(taken):
            taken.append([])
        taken[lvl].append((a, b))
        levels[q] = lvl
    return levels


def metric_figure(m: MetricAnalysis, rng: np.random.Generator, unit: str = "",
                  show_ns: bool = True, width_per_condition: float = 1.25,
                  label: str | None = None) -> Figure:
    """The figure of one metric (see the module docstring); ``label`` overrides the metric's
    humanised name, ``unit`` is appended to the y label in parentheses."""
    y = np.asarray(m.values, dtype=np.float64).reshape(len(m.participants), len(m.conditions))
    k = len(m.conditions)
    x = np.arange(k, dtype=np.float64)
    fig = Figure(figsize=(1.1 + width_per_condition * k, 3.9), dpi=200, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = [PALETTE[j % len(PALETTE)] for j in range(k)]
    for j in range(k):
        col = y[:, j]
        if col.size >= 2 and np.ptp(col) > 0:
            parts = ax.violinplot([col], positions=[x[j]], widths=0.72, showextrema=False)
            for body in parts["bodies"]:  # type: ignore[attr-defined]
                body.set_facecolor(colours[j])
                body.set_edgecolor(colours[j])
                body.set_alpha(0.28)
                body.set_linewidth(1.0)
    jit = rng.uniform(-JITTER, JITTER, size=y.shape)
    for j in range(k):
        ax.scatter(x[j] + jit[:, j], y[:, j], s=13, color=colours[j], alpha=0.85,
                   edgecolors="white", linewidths=0.4, zorder=3)
    means = np.array([d.mean for d in m.descriptives])
    ses = np.array([d.se if math.isfinite(d.se) else 0.0 for d in m.descriptives])
    ax.errorbar(x, means, yerr=ses, fmt="none", ecolor="black", elinewidth=1.3, capsize=5,
                capthick=1.3, zorder=4)
    ax.scatter(x, means, s=34, marker="D", color="black", edgecolors="white",
               linewidths=0.8, zorder=5)

    lo, hi = float(np.nanmin(y)), float(np.nanmax(y))
    span = hi - lo if hi > lo else max(abs(hi), 1.0)
    top = hi + 0.06 * span
    pairs = [(m.conditions.index(pt.a), m.conditions.index(pt.b)) for pt in m.pairwise]
    shown = [q for q, pt in enumerate(m.pairwise)
             if math.isfinite(pt.p) and (show_ns or sig_mark(pt.p) != "ns")]
    levels = _bracket_levels([pairs[q] for q in shown])
    step, tick = 0.11 * span, 0.025 * span
    for q, lvl in zip(shown, levels, strict=True):
        a, b = sorted(pairs[q])
        yb = top + lvl * step
        ax.plot([x[a], x[a], x[b], x[b]], [yb - tick, yb, yb, yb - tick], color="0.25",
                linewidth=0.9, solid_capstyle="butt", zorder=2)
        mark = sig_mark(m.pairwise[q].p)
        ax.text((x[a] + x[b]) / 2, yb + (0.004 if mark != "ns" else 0.012) * span, mark,
                ha="center", va="bottom", fontsize=9 if mark != "ns" else 7.5, color="0.1")
    n_levels = (max(levels) + 1) if levels else 0
    ax.set_ylim(lo - 0.08 * span, top + n_levels * step + 0.06 * span)
    ax.set_xlim(-0.6, k - 0.4)
    ax.set_xticks(x, list(m.conditions))
    label = label or metric_label(m.metric)
    ax.set_ylabel(f"{label} ({unit})" if unit else label)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    ax.tick_params(direction="out", length=3)
    ax.yaxis.grid(True, color="0.92", linewidth=0.6)
    ax.set_axisbelow(True)
    aov = m.anova
    if aov is not None:
        df1, df2 = aov.report_df
        sub = (f"F({fmt_df(df1)}, {fmt_df(df2)}) = {aov.f:.2f}, {fmt_p(aov.report_p)}"
               + (" (GG)" if aov.corrected else "") + f", n = {aov.n}")
    else:
        sub = f"n = {len(m.participants)}; ANOVA n/a"
    ax.set_title(f"{label}\n", fontsize=11, loc="center")
    ax.text(0.5, 1.02, sub, transform=ax.transAxes, ha="center", va="bottom", fontsize=8,
            color="0.3")
    return fig


def save_metric_plot(m: MetricAnalysis, stem: str | Path, rng: np.random.Generator,
                     formats: Sequence[str] = ("png", "svg"), unit: str = "",
                     show_ns: bool = True, label: str | None = None) -> list[Path]:
    """Write ``stem.png`` / ``stem.svg`` (``formats``) of :func:`metric_figure`; returns paths.

    The SVG has no timestamp (``metadata={"Date": None}``) and fixed element ids, so equal
    inputs and generator state give byte-identical files."""
    fig = metric_figure(m, rng, unit, show_ns, label=label)
    out: list[Path] = []
    # a fixed hash salt makes the SVG element ids (random by default) reproducible
    with rc_context({"svg.hashsalt": "ocu-sim"}):
        for fmt in formats:
            path = Path(stem).with_suffix(f".{fmt}")
            meta: dict[str, str | None] = {"Date": None} if fmt == "svg" else {}
            fig.savefig(path, format=fmt, metadata=meta)
            out.append(path)
    return out
