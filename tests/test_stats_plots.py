"""Plots (PNG, SVG) and the HTML report."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from ocu_server.experiment.plots import _bracket_levels, save_metric_plot
from ocu_server.experiment.report import (
    analyze_to_dir,
    anova_cell,
    fmt_p,
    fmt_unit,
    sig_mark,
    write_report,
)
from ocu_server.experiment.stats import StudyAnalysis, analyze, load_records_csv

DATA = Path(__file__).parent / "data"
METRICS = ("completion_time", "collisions", "nasa_tlx", "time_in_autonomy")


@pytest.fixture(scope="module")
def analysis() -> StudyAnalysis:
    return analyze(load_records_csv(DATA / "stats_study_missing.csv"),
                   conditions=["HI", "MI", "RI"], correlations=[("completion_time", "nasa_tlx")])


def test_stats_plot_png_and_svg_are_valid(analysis: StudyAnalysis, tmp_path: Path) -> None:
    m = analysis.metric("completion_time")
    files = save_metric_plot(m, tmp_path / "ct", rng=np.random.default_rng(0), unit="s")
    png, svg = files
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    root = ET.parse(svg).getroot()
    assert root.tag.endswith("svg")
    text = svg.read_text()
    assert "***" in text  # significance marks are text in the SVG
    # same seed -> identical SVG (no timestamp, seeded jitter)
    again = save_metric_plot(m, tmp_path / "ct2", rng=np.random.default_rng(0), unit="s")
    assert again[1].read_text() == text


def test_stats_plot_handles_constant_condition(tmp_path: Path) -> None:
    y = np.column_stack([np.full(6, 2.0), np.arange(6.0), np.arange(6.0) ** 1.5])
    recs = [{"participant": f"p{i}", "condition": c, "metric": "m", "value": float(y[i, j])}
            for i in range(6) for j, c in enumerate("ABC")]
    m = analyze(recs).metric("m")
    (png,) = save_metric_plot(m, tmp_path / "m", rng=np.random.default_rng(1), formats=["png"])
    assert png.stat().st_size > 5_000


def test_stats_report_contains_every_metric(analysis: StudyAnalysis, tmp_path: Path) -> None:
    paths = write_report(analysis, tmp_path / "out", title="Experiment 1",
                         units={"completion_time": "s"})
    html = paths["html"].read_text()
    for metric in METRICS:
        assert f'id="plot-{metric}"' in html
        assert f"<td>{metric}</td>" in html
        assert (tmp_path / "out" / "plots" / f"{metric}.png").exists()
        assert (tmp_path / "out" / "plots" / f"{metric}.svg").exists()
    assert html.count("data:image/png;base64,") == len(METRICS)
    assert "Greenhouse" in html and "Fisher LSD" in html and "Pearson" in html
    assert re.search(r"<h1>Experiment 1</h1>", html)
    for key in ("markdown", "summary_csv", "pairwise_csv", "json"):
        assert paths[key].stat().st_size > 100


def test_stats_formatting() -> None:
    assert fmt_p(0.0004) == "p < .001" and fmt_p(0.0234) == "p = .023"
    assert fmt_unit(0.263) == ".26" and fmt_unit(-0.5) == "-.50" and fmt_unit(1.0) == "1.00"
    assert [sig_mark(p) for p in (0.0001, 0.005, 0.03, 0.2, float("nan"))] == [
        "***", "**", "*", "ns", "ns"]


def test_stats_anova_cell_marks_gg(analysis: StudyAnalysis) -> None:
    a = analysis.metric("completion_time").anova
    assert a is not None and a.corrected
    cell = anova_cell(a)
    assert cell.startswith(f"F({a.df1_gg:.2f}, {a.df2_gg:.2f}) = ") and cell.endswith("(GG)")
    b = analysis.metric("nasa_tlx").anova
    assert b is not None and anova_cell(b).startswith("F(2, 22) = ")


def test_stats_bracket_levels_never_touch() -> None:
    pairs = [(0, 1), (0, 2), (1, 2)]
    lv = _bracket_levels(pairs)
    assert lv == [0, 2, 1]
    lv4 = _bracket_levels([(0, 1), (2, 3), (0, 3)])
    assert lv4 == [0, 0, 1]


def test_stats_analyze_to_dir_from_csv_two_conditions(tmp_path: Path) -> None:
    res, paths = analyze_to_dir(DATA / "stats_study.csv", tmp_path / "two",
                                metrics=["nasa_tlx"], conditions=["HI", "MI"],
                                labels={"nasa_tlx": "Workload (NASA-TLX)"})
    m = res.metric("nasa_tlx")
    assert m.ttest is not None and len(m.pairwise) == 1
    svg = paths["plot_nasa_tlx_svg"].read_text()
    assert "Workload (NASA-TLX)" in svg
    html = paths["html"].read_text()
    assert "Workload (NASA-TLX)" in html and "holds trivially" in html
