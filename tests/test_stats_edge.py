"""Edge cases of the statistics: two conditions, missing cells, constant data, input forms,
and closed forms (observed power, pooled LSD, contrasts, descriptives)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats as sps

from ocu_server.experiment.stats import (
    DegenerateDataError,
    StatsError,
    analyze,
    build_table,
    describe,
    helmert_contrasts,
    load_records_csv,
    observed_power,
    paired_ttest,
    pairwise_lsd,
    pearson,
    rm_anova,
)

DATA = Path(__file__).parent / "data"


def records(y: np.ndarray, metric: str = "m", conds: tuple[str, ...] = ("A", "B", "C")
            ) -> list[dict[str, Any]]:
    return [{"participant": f"p{i}", "condition": conds[j], "metric": metric,
             "value": float(y[i, j])} for i in range(y.shape[0]) for j in range(y.shape[1])]


def test_stats_two_conditions_f_is_t_squared_and_sphericity_trivial() -> None:
    rng = np.random.default_rng(1)
    y = rng.normal(10.0, 2.0, (10, 2)) + np.array([0.0, 1.5])
    res = analyze(records(y, conds=("A", "B")))
    m = res.metric("m")
    a = m.anova
    assert a is not None and m.ttest is not None
    assert a.f == pytest.approx(m.ttest.t**2, rel=1e-10)
    assert a.p == pytest.approx(m.ttest.p, rel=1e-10)
    s = a.sphericity
    assert (s.w, s.chi2, s.df, s.p, s.eps_gg, s.eps_hf, s.eps_lb) == (1.0, 0.0, 0, 1.0, 1.0,
                                                                      1.0, 1.0)
    assert not a.corrected
    assert any("2 conditions" in n for n in m.notes)
    t_ref = sps.ttest_rel(y[:, 0], y[:, 1])
    assert m.ttest.t == pytest.approx(float(t_ref.statistic), rel=1e-12)


def test_stats_missing_cells_drop_participants_and_say_so() -> None:
    full = load_records_csv(DATA / "stats_study.csv")
    part = load_records_csv(DATA / "stats_study_missing.csv")
    res = analyze(part, metrics=["nasa_tlx"], conditions=["HI", "MI", "RI"])
    m = res.metric("nasa_tlx")
    assert m.dropped == ("P03", "P07", "P12", "P15")
    assert len(m.participants) == 12
    assert all(d.n == 12 for d in m.descriptives)
    assert any("P03, P07, P12, P15" in n for n in m.notes)
    # equals the analysis of the full data restricted to the complete participants
    keep = set(m.participants)
    ref = analyze([r for r in full if r["participant"] in keep], metrics=["nasa_tlx"],
                  conditions=["HI", "MI", "RI"]).metric("nasa_tlx")
    assert ref.anova is not None and m.anova is not None
    assert m.anova.f == pytest.approx(ref.anova.f, rel=1e-12)


def test_stats_constant_data_is_a_clear_error() -> None:
    y = np.full((8, 3), 5.0)
    with pytest.raises(DegenerateDataError, match="no residual variance"):
        rm_anova(y)
    res = analyze(records(y))
    m = res.metric("m")
    assert m.anova is None and m.error is not None and "undefined" in m.error
    assert "n/a" in res.to_markdown()
    json.loads(res.to_json())  # still strict JSON
    with pytest.raises(DegenerateDataError):
        paired_ttest(y[:, 0], y[:, 1])
    with pytest.raises(DegenerateDataError, match="constant"):
        pearson(y[:, 0], np.arange(8.0))


def test_stats_perfect_additive_shift_is_degenerate() -> None:
    base = np.arange(6.0)[:, None]
    with pytest.raises(DegenerateDataError, match="same amounts"):
        rm_anova(base + np.array([0.0, 1.0, 3.0]))


def test_stats_bad_inputs() -> None:
    with pytest.raises(StatsError, match="no records"):
        analyze([])
    with pytest.raises(StatsError, match="lacks field"):
        analyze([{"participant": "a", "condition": "x", "value": 1.0}])
    with pytest.raises(StatsError, match="non-numeric"):
        analyze([{"participant": "a", "condition": "x", "metric": "m", "value": "fast"}])
    with pytest.raises(StatsError, match="unknown metric"):
        analyze(records(np.eye(3)), metrics=["nope"])
    with pytest.raises(StatsError, match="at least 2 complete"):
        rm_anova(np.ones((1, 3)))
    with pytest.raises(StatsError, match="at least 2 conditions"):
        analyze(records(np.ones((3, 1)), conds=("A",)))


def test_stats_dataframe_input_equals_records_and_duplicates_are_averaged() -> None:
    pd = pytest.importorskip("pandas")
    recs = load_records_csv(DATA / "stats_study.csv")
    a = analyze(recs, conditions=["HI", "MI", "RI"])
    b = analyze(pd.DataFrame(recs), conditions=["HI", "MI", "RI"])
    assert a.to_json() == b.to_json()
    rows = [{"participant": "p0", "condition": "A", "metric": "m", "value": 1.0},
            {"participant": "p0", "condition": "A", "metric": "m", "value": 3.0}]
    t = build_table(rows)
    assert t.values[0, 0, 0] == 2.0 and t.n_duplicates == 1


def test_stats_observed_power_is_spss_convention() -> None:
    """SPSS: lambda = F * df1 = df2 * np2 / (1 - np2) (MRC CBU's SPSS syntax form)."""
    rng = np.random.default_rng(3)
    y = rng.normal(0.0, 1.0, (14, 3)) + np.array([0.0, 0.4, 0.9]) + rng.normal(0, 1, (14, 1))
    a = rm_anova(y)
    lam = a.df2 * a.np2 / (1.0 - a.np2)
    ref = 1.0 - sps.ncf.cdf(sps.f.ppf(0.95, a.df1, a.df2), a.df1, a.df2, lam)
    assert a.power == pytest.approx(ref, rel=1e-9)
    lam_gg = a.df2_gg * a.np2 / (1.0 - a.np2)
    ref_gg = sps.ncf.sf(sps.f.ppf(0.95, a.df1_gg, a.df2_gg), a.df1_gg, a.df2_gg, lam_gg)
    assert a.power_gg == pytest.approx(ref_gg, rel=1e-9)
    assert 0.0 < observed_power(0.5, 2, 30) < observed_power(5.0, 2, 30) < 1.0
    # at F = 0 the noncentrality is 0: power = alpha
    assert observed_power(0.0, 2, 30) == pytest.approx(0.05, rel=1e-9)


def test_stats_pooled_lsd_uses_ms_error() -> None:
    rng = np.random.default_rng(4)
    y = rng.normal(0.0, 1.0, (12, 3)) + np.array([0.0, 0.5, 1.0])
    a = rm_anova(y)
    pts = pairwise_lsd(y, ("A", "B", "C"), error_term="pooled")
    se = math.sqrt(2 * a.ms_error / 12)
    for pt in pts:
        assert pt.se == pytest.approx(se, rel=1e-12)
        assert pt.df == a.df2
        assert pt.p == pytest.approx(2 * sps.t.sf(abs(pt.mean_diff / se), a.df2), rel=1e-10)
        assert pt.ci_high - pt.ci_low == pytest.approx(2 * sps.t.ppf(0.975, a.df2) * se)


def test_stats_helmert_contrasts_are_orthonormal() -> None:
    for k in (2, 3, 5):
        c = helmert_contrasts(k)
        assert c.shape == (k, k - 1)
        np.testing.assert_allclose(c.T @ c, np.eye(k - 1), atol=1e-14)
        np.testing.assert_allclose(c.sum(axis=0), 0.0, atol=1e-14)


def test_stats_compound_symmetry_gives_w_near_one() -> None:
    rng = np.random.default_rng(5)
    subj = rng.normal(0, 3, (4000, 1))
    a = rm_anova(subj + rng.normal(0, 1, (4000, 4)))
    assert a.sphericity.w == pytest.approx(1.0, abs=0.01)
    assert 1.0 >= a.sphericity.eps_hf >= a.sphericity.eps_gg > 0.99


def test_stats_descriptives() -> None:
    d = describe([1.0, 2.0, 3.0, 10.0], "X")
    assert (d.n, d.mean, d.median, d.min, d.max) == (4, 4.0, 2.5, 1.0, 10.0)
    assert d.sd == pytest.approx(math.sqrt(np.var([1, 2, 3, 10], ddof=1)))
    assert d.se == pytest.approx(d.sd / 2)


def test_stats_outputs_csv_json_markdown(tmp_path: Path) -> None:
    recs = load_records_csv(DATA / "stats_study.csv")
    res = analyze(recs, conditions=["HI", "MI", "RI"],
                  correlations=[("completion_time", "nasa_tlx")])
    md = res.to_markdown()
    for metric in ("completion_time", "collisions", "nasa_tlx", "time_in_autonomy"):
        assert f"| {metric} |" in md
    line = next(x for x in md.splitlines() if x.startswith("| completion_time | 16 |"))
    assert "(GG)" in line and "η²p" in line and line.count("(") >= 5
    text = res.to_csv(tmp_path / "s.csv")
    assert (tmp_path / "s.csv").read_text() == text
    header = text.splitlines()[0].split(",")
    assert {"metric", "F", "p_gg", "np2", "mean_HI", "sd_RI"} <= set(header)
    assert len(text.splitlines()) == 5
    d = json.loads(res.to_json())
    ct = next(m for m in d["metrics"] if m["metric"] == "completion_time")
    assert ct["anova"]["corrected"] is True
    assert ct["anova"]["report_df1"] == pytest.approx(ct["anova"]["df1_gg"])
    assert len(d["correlations"]) == 4
    assert res.pairwise_csv().count("\n") == 1 + 4 * 3


def test_stats_constant_pair_difference_is_reported_undefined() -> None:
    rng = np.random.default_rng(0)
    y = rng.normal(0, 1, (6, 3))
    y[:, 1] = y[:, 0] + 1.0
    res = analyze(records(y))
    m = res.metric("m")
    ab = m.pairwise[0]
    assert (ab.a, ab.b) == ("A", "B") and math.isnan(ab.t) and math.isnan(ab.p)
    assert ab.mean_diff == pytest.approx(-1.0)
    assert any("same amount" in n for n in m.notes)
    assert "t(5) = n/a" in res.to_markdown()
    assert not math.isnan(m.pairwise[1].t)
