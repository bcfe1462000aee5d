"""Statistics against pingouin 0.7 golden values (tests/data/stats_golden.json, made by
scripts/gen_stats_golden.py on the committed CSV files): every figure to 1e-6 (relative, or
absolute near 0)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ocu_server.experiment.stats import (
    StudyAnalysis,
    analyze,
    build_table,
    load_records_csv,
    pearson,
    power_rm_anova,
    rm_anova,
    sphericity,
)

DATA = Path(__file__).parent / "data"
GOLDEN: dict[str, Any] = json.loads((DATA / "stats_golden.json").read_text())
DATASETS = sorted(GOLDEN["datasets"])
CONDS = ("HI", "MI", "RI")


def close(ours: float, theirs: float | None, abs_tol: float = 1e-12) -> bool:
    if theirs is None:
        return math.isnan(ours)
    return math.isclose(ours, theirs, rel_tol=1e-6, abs_tol=abs_tol)


def assert_close(ours: float, theirs: float | None, what: str, abs_tol: float = 1e-12) -> None:
    assert close(ours, theirs, abs_tol), f"{what}: ours {ours!r} != pingouin {theirs!r}"


_CACHE: dict[str, StudyAnalysis] = {}


def study(name: str) -> StudyAnalysis:
    if name not in _CACHE:
        recs = load_records_csv(DATA / GOLDEN["datasets"][name]["file"])
        _CACHE[name] = analyze(recs, conditions=CONDS)
    return _CACHE[name]


def metric_cases() -> list[tuple[str, str]]:
    return [(d, m) for d in DATASETS for m in sorted(GOLDEN["datasets"][d]["metrics"])]


@pytest.mark.parametrize(("dataset", "metric"), metric_cases())
def test_stats_rm_anova_matches_pingouin(dataset: str, metric: str) -> None:
    g = GOLDEN["datasets"][dataset]["metrics"][metric]
    ga = g["anova"]
    m = study(dataset).metric(metric)
    a = m.anova
    assert a is not None
    assert a.n == g["n"] == len(m.participants)
    for ours, key in ((a.ss_effect, "ss_effect"), (a.ss_error, "ss_error"),
                      (float(a.df1), "df1"), (float(a.df2), "df2"), (a.ms_effect, "ms_effect"),
                      (a.ms_error, "ms_error"), (a.f, "f"), (a.p, "p"), (a.np2, "np2"),
                      (a.ng2, "ng2"), (a.sphericity.eps_gg, "eps_gg"), (a.p_gg, "p_gg"),
                      (a.sphericity.w, "w"), (a.sphericity.p, "p_spher")):
        assert_close(ours, ga[key], f"{dataset}/{metric} {key}")


@pytest.mark.parametrize(("dataset", "metric"), metric_cases())
def test_stats_sphericity_and_epsilons_match_pingouin(dataset: str, metric: str) -> None:
    g = GOLDEN["datasets"][dataset]["metrics"][metric]
    a = study(dataset).metric(metric).anova
    assert a is not None
    s = a.sphericity
    gs = g["sphericity"]
    assert_close(s.w, gs["w"], "W")
    assert_close(s.chi2, gs["chi2"], "chi2")
    assert s.df == gs["df"]
    assert_close(s.p, gs["p"], "Mauchly p")
    assert (not s.violated()) == gs["met"]
    assert_close(s.eps_gg, g["epsilon"]["gg"], "eps GG")
    assert_close(s.eps_hf, g["epsilon"]["hf"], "eps HF")
    assert_close(s.eps_lb, g["epsilon"]["lb"], "eps LB")
    # the committed data has exactly one metric violating sphericity, corrected in the table
    assert a.corrected == (metric == "completion_time")
    assert a.report_p == (a.p_gg if a.corrected else a.p)


@pytest.mark.parametrize(("dataset", "metric"), metric_cases())
def test_stats_pairwise_lsd_matches_pingouin(dataset: str, metric: str) -> None:
    g = GOLDEN["datasets"][dataset]["metrics"][metric]
    pairs = {(p.a, p.b): p for p in study(dataset).metric(metric).pairwise}
    assert len(pairs) == len(g["pairwise"]) == 3
    for gp in g["pairwise"]:
        p = pairs[(gp["a"], gp["b"])]
        assert_close(p.t, gp["t"], "t")
        assert_close(p.df, gp["df"], "df")
        assert_close(p.p, gp["p"], "p")
        assert_close(p.dz, gp["dz"], "dz")
    for gt in g["ttest"]:
        p = pairs[(gt["a"], gt["b"])]
        assert_close(p.t, gt["t"], "ttest t")
        assert_close(p.p, gt["p"], "ttest p")
        assert_close(p.ci_low, gt["ci_low"], "CI low")
        assert_close(p.ci_high, gt["ci_high"], "CI high")
        assert_close(abs(p.d_av), gt["d_av"], "d_av")


@pytest.mark.parametrize(("dataset", "metric"), metric_cases())
def test_stats_two_condition_anova_matches_pingouin(dataset: str, metric: str) -> None:
    g = GOLDEN["datasets"][dataset]["metrics"][metric]["anova_two"]
    recs = load_records_csv(DATA / GOLDEN["datasets"][dataset]["file"])
    y, _, _ = build_table(recs, [metric], ["HI", "MI"]).wide(metric)
    a = rm_anova(y)
    for ours, key in ((a.f, "f"), (a.p, "p"), (a.np2, "np2"), (a.ng2, "ng2"),
                      (a.sphericity.eps_gg, "eps_gg"), (float(a.df2), "df2")):
        assert_close(ours, g[key], key)
    assert not a.corrected
    assert a.p_gg == pytest.approx(a.p, rel=1e-12)  # eps = 1 with two conditions


@pytest.mark.parametrize("dataset", DATASETS)
def test_stats_correlations_match_pingouin(dataset: str) -> None:
    ds = GOLDEN["datasets"][dataset]
    pairs = sorted({(c["a"], c["b"]) for c in ds["correlations"]})
    res = analyze(load_records_csv(DATA / ds["file"]), conditions=CONDS, correlations=pairs)
    ours = {(c.a, c.b, c.condition): c for c in res.correlations}
    assert len(ours) == len(ds["correlations"])
    for gc in ds["correlations"]:
        c = ours[(gc["a"], gc["b"], gc["condition"])]
        assert c.n == gc["n"]
        assert_close(c.r, gc["r"], "r")
        assert_close(c.p, gc["p"], "p")
        # pingouin rounds its correlation CI to 6 decimals
        assert abs(c.ci_low - gc["ci_low"]) <= 5.1e-7
        assert abs(c.ci_high - gc["ci_high"]) <= 5.1e-7


@pytest.mark.parametrize("dataset", DATASETS)
def test_stats_power_rm_anova_matches_pingouin(dataset: str) -> None:
    for g in GOLDEN["datasets"][dataset]["metrics"].values():
        for case in g["power_rm_anova"]:
            ours = power_rm_anova(case["eta_squared"], case["m"], case["n"], corr=case["corr"],
                                  epsilon=case["epsilon"])
            assert_close(ours, case["power"], "power_rm_anova")


def test_stats_anova_f_matches_statsmodels_anovarm() -> None:
    """Independent cross-check of F, dfs and p with statsmodels' AnovaRM."""
    sm = pytest.importorskip("statsmodels.stats.anova")
    pd = pytest.importorskip("pandas")
    df = pd.read_csv(DATA / "stats_study.csv")
    for metric in sorted(set(df["metric"])):
        sub = df[df["metric"] == metric]
        res = sm.AnovaRM(sub, depvar="value", subject="participant", within=["condition"]).fit()
        row = res.anova_table.iloc[0]
        a = study("study").metric(metric).anova
        assert a is not None
        assert a.f == pytest.approx(float(row["F Value"]), rel=1e-9)
        assert a.df2 == int(row["Den DF"])
        assert a.p == pytest.approx(float(row["Pr > F"]), rel=1e-6, abs=1e-15)


def test_stats_sphericity_invariant_to_condition_order() -> None:
    recs = load_records_csv(DATA / "stats_study.csv")
    y, _, _ = build_table(recs, ["completion_time"], CONDS).wide("completion_time")
    s1 = sphericity(y)
    s2 = sphericity(y[:, [2, 0, 1]])
    assert s2.w == pytest.approx(s1.w, rel=1e-12)
    assert s2.eps_gg == pytest.approx(s1.eps_gg, rel=1e-12)
    assert s2.p == pytest.approx(s1.p, rel=1e-10)


def test_stats_pearson_matches_closed_form() -> None:
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    y = np.array([2.0, 1.0, 4.0, 3.0, 6.0, 5.0])
    c = pearson(x, y)
    r = float(np.corrcoef(x, y)[0, 1])
    assert c.r == pytest.approx(r, rel=1e-12)
    z, se = math.atanh(r), 1 / math.sqrt(6 - 3)
    assert c.ci_low == pytest.approx(math.tanh(z - 1.959963984540054 * se), rel=1e-9)
    assert c.ci_high == pytest.approx(math.tanh(z + 1.959963984540054 * se), rel=1e-9)
