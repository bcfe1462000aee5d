"""``ocu-sim analyze`` defaults and figure quality: the baseline only in the secondary-task
metrics, "not estimable" for a degenerate Mauchly chi², labels and units from the metric table,
one colour per condition, no plot of a constant, dot plots for counts and bars for 0/1, an
error-bar caption, and a readable fit heat map."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.collections import PathCollection, PolyCollection

from ocu_server.experiment.analysis_cli import metric_conditions
from ocu_server.experiment.fit import FitResult
from ocu_server.experiment.metric_labels import METRIC_INFO, axis_label
from ocu_server.experiment.metrics import METRIC_NAMES
from ocu_server.experiment.plots import condition_colours, fit_heatmap_figure, metric_figure
from ocu_server.experiment.report import analyze_to_dir, markdown_tables
from ocu_server.experiment.stats import analyze

RNG = np.random.default_rng(7)
PARTS = [f"P{i}" for i in range(1, 9)]


def _records() -> list[dict[str, Any]]:
    """A study with a baseline: drive metrics only in HI/MI, task metrics in all three."""
    recs: list[dict[str, Any]] = []

    def add(p: str, c: str, m: str, v: float) -> None:
        recs.append({"participant": p, "condition": c, "metric": m, "value": v})

    for i, p in enumerate(PARTS):
        add(p, "baseline", "duration_s", 34.0 + i)
        add(p, "baseline", "task_time_s", 30.0 + RNG.normal(0, 3))
        add(p, "baseline", "completed", 1.0)
        for j, c in enumerate(("HI", "MI")):
            add(p, c, "duration_s", 360.0 + 10 * j + RNG.normal(0, 20))
            add(p, c, "completion_time_s", 350.0 + 10 * j + RNG.normal(0, 20))
            add(p, c, "score_s", 360.0 + 10 * j + RNG.normal(0, 20))
            add(p, c, "task_time_s", 40.0 + 5 * j + RNG.normal(0, 3))
            add(p, c, "collisions", float(RNG.integers(0, 3)))
            add(p, c, "completed", float((i + j) % 3 != 0))
            add(p, c, "pct_autonomy", float(20 + 40 * RNG.random()))
            add(p, c, "loa_switches_system", 0.0)
    return recs


def test_every_metric_has_a_label_and_unit() -> None:
    assert set(METRIC_NAMES) <= set(METRIC_INFO)
    assert axis_label("completion_time_s") == "Completion time (s)"
    assert axis_label("loa_switches_emics") == "LOA switches by EMICS (count)"


def test_baseline_only_in_secondary_task_metrics(tmp_path: Path) -> None:
    recs = _records()
    per = metric_conditions(recs)
    assert per["completion_time_s"] == ["HI", "MI"] and "task_time_s" not in per
    res, _ = analyze_to_dir(recs, tmp_path, metric_conditions=per)
    for name in ("completion_time_s", "score_s", "duration_s"):
        m = res.metric(name)
        assert m.conditions == ("HI", "MI") and len(m.participants) == len(PARTS)
        assert m.anova is not None and not m.dropped
    assert res.metric("task_time_s").conditions == ("baseline", "HI", "MI")
    # the main table: one column per condition, "—" where a metric is not compared
    md = markdown_tables(res)
    row = next(line for line in md.splitlines() if line.startswith("| duration_s |"))
    assert row.count("—") == 1
    assert "dropped" not in md


def test_degenerate_sphericity_is_not_estimable() -> None:
    recs = []
    for i, p in enumerate(PARTS):
        a = float(RNG.normal(10, 2))
        for c, v in (("A", a), ("B", float(RNG.normal(12, 2))), ("C", a + 3.0)):
            recs.append({"participant": p, "condition": c, "metric": "m", "value": v + i})
    res = analyze(recs)
    assert res.metric("m").anova is not None
    assert not np.isfinite(res.metric("m").anova.sphericity.chi2)  # type: ignore[union-attr]
    md = markdown_tables(res)
    assert "not estimable" in md and "| inf |" not in md and " inf " not in md


def _scatter_colours(fig: Any) -> list[tuple[float, ...]]:
    ax = fig.axes[0]
    return [tuple(np.round(c.get_facecolor()[0], 3)) for c in ax.collections
            if isinstance(c, PathCollection) and len(c.get_offsets()) == len(PARTS)]


def test_figures_label_colour_and_scale(tmp_path: Path) -> None:
    recs = _records()
    res = analyze(recs, metric_conditions=metric_conditions(recs))
    colours = condition_colours(res.conditions)
    ct = metric_figure(res.metric("completion_time_s"), np.random.default_rng(0),
                       colours=colours)
    ax = ct.axes[0]
    assert ax.get_ylabel() == "Completion time (s)"
    assert any(isinstance(c, PolyCollection) for c in ax.collections)  # violins
    assert "standard error" in ct._supxlabel.get_text()  # type: ignore[attr-defined]
    tt = metric_figure(res.metric("task_time_s"), np.random.default_rng(0), colours=colours)
    # HI has the same colour in a plot with the baseline and in one without it
    assert _scatter_colours(ct)[0] == _scatter_colours(tt)[1]
    coll = metric_figure(res.metric("collisions"), np.random.default_rng(0), colours=colours)
    assert not any(isinstance(c, PolyCollection) for c in coll.axes[0].collections)  # dots
    ticks = coll.axes[0].get_yticks()
    assert np.allclose(ticks, np.round(ticks)) and ticks.min() >= 0
    done = metric_figure(res.metric("completed"), np.random.default_rng(0), colours=colours)
    bars = [p.get_height() for p in done.axes[0].patches]
    assert len(bars) == 2 and max(bars) <= 100 and done.axes[0].get_ylabel().startswith(
        "Route completed (% of participants)")
    pct = metric_figure(res.metric("pct_autonomy"), np.random.default_rng(0), colours=colours)
    yt = pct.axes[0].get_yticks()
    assert yt.max() <= 100 and yt.min() >= 0  # fits the data, no 0-160 % axis


def test_constant_metric_is_not_plotted(tmp_path: Path) -> None:
    recs = _records()
    _, paths = analyze_to_dir(recs, tmp_path, metric_conditions=metric_conditions(recs))
    assert "plot_loa_switches_system_png" not in paths
    assert "plot_completion_time_s_png" in paths and "plot_completed_png" in paths
    html = paths["html"].read_text()
    assert "Not plotted: loa_switches_system (the same value 0 in every trial)" in html
    assert "standard error of the mean" in html


def test_fit_heat_map_is_readable() -> None:
    cost = np.array([[40.0, 38.0, 45.0], [42.0, 36.5, 41.0]])
    res = FitResult(names=("alpha", "threshold"), values=((0.04, 0.06), (0.05, 0.07, 0.09)),
                    cost=cost, best={"alpha": 0.06, "threshold": 0.07}, best_cost=36.5,
                    trials=4)
    fig = fit_heatmap_figure(res, study="s1", switcher="threshold", window_s=5, penalty_s=5)
    ax, bar = fig.axes
    assert "Fit of the threshold switcher" in ax.get_title()
    assert "alpha = 0.06, threshold = 0.07" in ax.get_title()
    assert "cost" in bar.get_ylabel() and "(s" in bar.get_ylabel()
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("threshold", "alpha")
    star = [line for line in ax.get_lines() if line.get_marker() == "*"]
    assert len(star) == 1 and star[0].get_xydata().tolist() == [[0.07, 0.06]]


def test_fit_curve_for_one_parameter() -> None:
    res = FitResult(names=("alpha",), values=((0.02, 0.04, 0.06),),
                    cost=np.array([5.0, 3.0, 4.0]), best={"alpha": 0.04}, best_cost=3.0,
                    trials=2)
    ax = fit_heatmap_figure(res).axes[0]
    assert "alpha = 0.04" in ax.get_title()
    assert any(line.get_marker() == "*" for line in ax.get_lines())
