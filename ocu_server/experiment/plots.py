"""Per-metric plots in the style of the original papers (matplotlib, Agg, no display).

Each condition gets a violin (kernel density of the participants' values), the individual
data points (horizontally jittered with a ``numpy.random.Generator`` passed in, so files are
reproducible), and the mean with standard-error bars; brackets above the data carry the Fisher
LSD pairwise results (``***``, ``**``, ``*``, ``ns``). Small counts get a dot plot (equal
values side by side) instead of violins, 0/1 metrics a bar of the proportion. Labels and units
come from :mod:`~ocu_server.experiment.metric_labels`; each condition keeps one colour in every
plot of a study; the value axis spans the data; a caption says what the error bars are. The
figure uses matplotlib's object API (``Figure`` + Agg canvas), never pyplot's global state.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from ocu_server.experiment.metric_labels import METRIC_INFO, metric_info
from ocu_server.experiment.report import fmt_df, fmt_p, sig_mark
from ocu_server.experiment.stats import MetricAnalysis

if TYPE_CHECKING:
    from ocu_server.experiment.fit import FitResult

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


def condition_colours(conditions: Sequence[str]) -> dict[str, str]:
    """One fixed colour per condition of a study (its order), the same in every plot."""
    return {c: PALETTE[j % len(PALETTE)] for j, c in enumerate(conditions)}


def is_constant(m: MetricAnalysis) -> bool:
    """True when every value of the metric is the same (nothing to plot or compare)."""
    y = np.asarray(m.values, dtype=np.float64)
    return y.size == 0 or bool(np.nanmax(y) == np.nanmin(y))


def plot_scale(m: MetricAnalysis) -> str:
    """``binary``, ``count``, ``percent`` or ``continuous``: from the metric table, else from
    the data (whole numbers no larger than 12 are counts)."""
    info = METRIC_INFO.get(m.metric)
    y = np.asarray(m.values, dtype=np.float64)
    if info is not None:
        return info.scale
    if y.size and np.all(y == np.round(y)) and np.nanmin(y) >= 0 and np.nanmax(y) <= 12:
        return "count"
    return "continuous"


ERROR_BAR_CAPTION = "Diamonds: mean; error bars: ±1 standard error of the mean across participants"


def _dot_offsets(col: npt.NDArray[np.float64], width: float = 0.32) -> npt.NDArray[np.float64]:
    """Horizontal offsets of a dot plot: equal values side by side, centred (category units)."""
    off = np.zeros(col.shape)
    for v in np.unique(col):
        idx = np.nonzero(col == v)[0]
        n = idx.size
        step = min(0.07, 2 * width / max(n - 1, 1))
        off[idx] = (np.arange(n) - (n - 1) / 2) * step
    return off


def metric_figure(m: MetricAnalysis, rng: np.random.Generator, unit: str = "",
                  show_ns: bool = True, width_per_condition: float = 1.25,
                  label: str | None = None, colours: dict[str, str] | None = None) -> Figure:
    """The figure of one metric (see the module docstring). ``label``/``unit`` override the
    metric table's (:mod:`~ocu_server.experiment.metric_labels`); ``colours`` maps condition ->
    colour (default: :func:`condition_colours` of the metric's conditions)."""
    info = metric_info(m.metric)
    label = label or info.label
    unit = unit or info.unit
    scale = plot_scale(m)
    y = np.asarray(m.values, dtype=np.float64).reshape(len(m.participants), len(m.conditions))
    factor = 100.0 if scale == "binary" else 1.0  # 0/1 shown as % of participants
    y = y * factor
    k = len(m.conditions)
    x = np.arange(k, dtype=np.float64)
    fig = Figure(figsize=(1.1 + width_per_condition * k, 4.2), dpi=200, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    cmap = colours or condition_colours(m.conditions)
    cols = [cmap.get(c, PALETTE[j % len(PALETTE)]) for j, c in enumerate(m.conditions)]
    means = np.array([d.mean for d in m.descriptives]) * factor
    ses = np.array([d.se if math.isfinite(d.se) else 0.0 for d in m.descriptives]) * factor
    if scale == "binary":
        ax.bar(x, means, width=0.6, color=cols, alpha=0.55, edgecolor=cols, linewidth=1.0,
               zorder=2)
    else:
        for j in range(k):
            col = y[:, j]
            if scale in ("continuous", "percent") and col.size >= 2 and np.ptp(col) > 0:
                parts = ax.violinplot([col], positions=[x[j]], widths=0.72, showextrema=False)
                for body in parts["bodies"]:  # type: ignore[attr-defined]
                    body.set_facecolor(cols[j])
                    body.set_edgecolor(cols[j])
                    body.set_alpha(0.28)
                    body.set_linewidth(1.0)
        jit = rng.uniform(-JITTER, JITTER, size=y.shape)
        for j in range(k):
            off = _dot_offsets(y[:, j]) if scale == "count" else jit[:, j]
            ax.scatter(x[j] + off, y[:, j], s=16 if scale == "count" else 13, color=cols[j],
                       alpha=0.85, edgecolors="white", linewidths=0.4, zorder=3)
    ax.errorbar(x, means, yerr=ses, fmt="none", ecolor="black", elinewidth=1.3, capsize=5,
                capthick=1.3, zorder=4)
    ax.scatter(x, means, s=34, marker="D", color="black", edgecolors="white",
               linewidths=0.8, zorder=5)

    shown_vals = means if scale == "binary" else y
    lo = float(np.nanmin(np.concatenate([np.ravel(shown_vals), means - ses])))
    hi = float(np.nanmax(np.concatenate([np.ravel(shown_vals), means + ses])))
    if scale in ("binary", "count", "percent"):
        lo = 0.0 if scale != "percent" else max(0.0, lo)
    if scale in ("binary", "percent"):
        hi = min(100.0, hi) if scale == "percent" else max(hi, 1.0)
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
    bottom = lo - (0.04 if scale in ("binary", "count") else 0.08) * span
    ax.set_ylim(bottom, top + n_levels * step + 0.06 * span)
    # the value axis covers the data only; the room above it is for the brackets
    ticks = [t for t in ax.get_yticks() if lo - 1e-9 <= t <= hi + 1e-9]
    if scale == "count":
        ticks = [t for t in ticks if abs(t - round(t)) < 1e-9] or ticks
    ax.set_yticks(ticks)
    if ticks:
        ax.spines["left"].set_bounds(min(ticks[0], lo), max(ticks[-1], hi))
    ax.set_xlim(-0.6, k - 0.4)
    ax.set_xticks(x, list(m.conditions))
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
    caption = ERROR_BAR_CAPTION + ("; bars: % of participants" if scale == "binary" else "")
    width_chars = int(fig.get_figwidth() * 17)  # ~characters per line at 6 pt
    fig.supxlabel(textwrap.fill(caption, width_chars), fontsize=6, color="0.35")  # room kept
    return fig


def save_metric_plot(m: MetricAnalysis, stem: str | Path, rng: np.random.Generator,
                     formats: Sequence[str] = ("png", "svg"), unit: str = "",
                     show_ns: bool = True, label: str | None = None,
                     colours: dict[str, str] | None = None) -> list[Path]:
    """Write ``stem.png`` / ``stem.svg`` (``formats``) of :func:`metric_figure`; returns paths.

    The SVG has no timestamp (``metadata={"Date": None}``) and fixed element ids, so equal
    inputs and generator state give byte-identical files."""
    fig = metric_figure(m, rng, unit, show_ns, label=label, colours=colours)
    out: list[Path] = []
    # a fixed hash salt makes the SVG element ids (random by default) reproducible
    with rc_context({"svg.hashsalt": "ocu-sim"}):
        for fmt in formats:
            path = Path(stem).with_suffix(f".{fmt}")
            meta: dict[str, str | None] = {"Date": None} if fmt == "svg" else {}
            fig.savefig(path, format=fmt, metadata=meta)
            out.append(path)
    return out


def fit_heatmap_figure(result: FitResult, study: str = "", switcher: str = "",
                       window_s: float | None = None, penalty_s: float | None = None) -> Figure:
    """The cost of a switcher fit over its grid: a heat map for two parameters (colour bar
    labelled with the cost, best point marked and annotated), a curve for one."""
    fig = Figure(figsize=(6.4, 5.0), dpi=200, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    best_txt = ", ".join(f"{k} = {v:g}" for k, v in result.best.items())
    cost = np.asarray(result.cost, dtype=np.float64)
    if len(result.names) == 1:
        xs = np.asarray(result.values[0])
        ax.plot(xs, cost, marker="o", color=PALETTE[0], linewidth=1.2, markersize=4)
        bx = result.best[result.names[0]]
        ax.plot([bx], [result.best_cost], marker="*", color=PALETTE[5], markersize=14,
                markeredgecolor="black", zorder=5)
        ax.set_xlabel(result.names[0])
        ax.set_ylabel("Fit cost over all HI trials (s)")
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    elif len(result.names) == 2:
        ys, xs = (np.asarray(v, dtype=np.float64) for v in result.values)
        im = ax.pcolormesh(_cell_edges(xs), _cell_edges(ys), cost, cmap="viridis",
                           shading="flat")
        bar = fig.colorbar(im, ax=ax)
        bar.set_label("Fit cost over all HI trials (s; lower is better)")
        bx, by = result.best[result.names[1]], result.best[result.names[0]]
        ax.plot([bx], [by], marker="*", color="white", markersize=16, markeredgecolor="black",
                markeredgewidth=1.0, linestyle="none")
        ax.set_xlabel(result.names[1])
        ax.set_ylabel(result.names[0])
    else:
        raise ValueError("a heat map needs one or two grid parameters")
    what = f"{switcher} switcher" if switcher else "switcher"
    ax.set_title(f"Fit of the {what} to the operators' HI switches"
                 + (f" (study {study})" if study else "")
                 + f"\n\u2605 best: {best_txt}", fontsize=10)
    parts = [f"best cost {result.best_cost:.1f} s", f"{result.trials} trial(s)"]
    if window_s is not None:
        parts.append(f"window {window_s:g} s")
    if penalty_s is not None:
        parts.append(f"penalty {penalty_s:g} s")
    fig.supxlabel("; ".join(parts), fontsize=7, color="0.3")
    return fig


def save_fit_heatmap(result: FitResult, path: str | Path, **kw: Any) -> Path:
    """Write :func:`fit_heatmap_figure` to ``path`` (PNG; folders created); returns it."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig_ = fit_heatmap_figure(result, **kw)
    fig_.savefig(p, format=p.suffix.lstrip(".") or "png")
    return p


def _cell_edges(v: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    """Edges of cells centred on the grid values (evenly spaced or not)."""
    if v.size == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[1:] + v[:-1]) / 2
    return np.concatenate([[v[0] - (mid[0] - v[0])], mid, [v[-1] + (v[-1] - mid[-1])]])
