"""Statistics of a within-subject study, analysed as the original EMICS papers were.

Input: a tidy long table, either a list of records ``{participant, condition, metric, value}``
or a pandas DataFrame with those columns (duck-typed: anything with ``to_dict("records")``).
Per metric: one-way repeated-measures ANOVA with Mauchly's test of sphericity and the
Greenhouse–Geisser correction when it is violated, effect sizes and observed power; Fisher LSD
(unadjusted) pairwise comparisons; descriptives per condition; and two-tailed Pearson
correlations between chosen metrics. Every figure pingouin 0.7 also computes equals pingouin's
to 1e-6 (golden values in ``tests/data/stats_golden.json``, made by
``scripts/gen_stats_golden.py``; in practice to ~1e-13); pingouin itself is GPL-3 and never
imported here. Two deliberate differences: with 2 conditions Mauchly's W is 1 (pingouin: NaN),
and observed power (which pingouin lacks) follows SPSS.

Conventions (each chosen to match the original SPSS analyses and pingouin, see the docstrings):

* Missing cells: listwise deletion per metric — a participant without a value in every
  condition is dropped from that metric's ANOVA, pairwise tests and descriptives (as SPSS GLM
  repeated measures, pingouin and JASP do); the result names the dropped participants.
  Duplicate (participant, condition, metric) records are averaged (as pingouin's pivot does),
  with a note.
* Effect size: SPSS's GLM repeated measures prints only *partial* eta squared
  ``np2 = SS_effect / (SS_effect + SS_error)``, and the papers report "eta squared" next to
  SPSS's "observed power", so the papers' eta squared is taken to be ``np2``; the generalised
  ``ng2 = SS_effect / (SS_effect + SS_subjects + SS_error)`` (= classic eta squared in a one-way
  design) is reported too. Names follow pingouin (``np2``, ``ng2``).
* Observed power: SPSS's convention, noncentrality ``lambda = F * df1`` with the test's own
  (for GG: corrected) degrees of freedom, power = P(F' > F_crit(alpha)) under the noncentral F.
  pingouin has no observed power; its a-priori :func:`power_rm_anova` (G*Power formula) is
  provided separately and golden-tested.
* Mauchly: W and chi2 as SPSS/R/pingouin; the p-value includes R's second-order term
  (``mauchly.test``, as pingouin); the first-order p (SPSS) is given as ``p_first_order``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from itertools import combinations
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy import stats as sps

FloatArray = npt.NDArray[np.float64]
ErrorTerm = Literal["paired", "pooled"]
EffectSize = Literal["np2", "ng2"]
COLUMNS = ("participant", "condition", "metric", "value")


class StatsError(ValueError):
    """The data cannot be analysed as asked (missing columns, no variance, too few cases)."""


class DegenerateDataError(StatsError):
    """A test is undefined for these data, e.g. constant values (no residual variance)."""


# -- input ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LongTable:
    """The study as a cube: ``values[m, p, c]`` of metric m, participant p, condition c (NaN =
    missing). Orders are those of first appearance unless given."""

    participants: tuple[str, ...]
    conditions: tuple[str, ...]
    metrics: tuple[str, ...]
    values: FloatArray
    n_duplicates: int = 0

    def wide(self, metric: str, conditions: Sequence[str] | None = None
             ) -> tuple[FloatArray, tuple[str, ...], tuple[str, ...]]:
        """Complete-case (n, k) matrix of ``metric`` over ``conditions`` (default all, in the
        table's order); kept and dropped participants."""
        if metric not in self.metrics:
            raise StatsError(f"unknown metric {metric!r}; have {list(self.metrics)}")
        y = self.values[self.metrics.index(metric)]
        if conditions is not None:
            y = y[:, [self.conditions.index(c) for c in conditions]]
        present = ~np.isnan(y)
        any_value = present.any(axis=1)
        complete = present.all(axis=1)
        kept = tuple(p for p, ok in zip(self.participants, complete, strict=True) if ok)
        dropped = tuple(p for p, ok, a in zip(self.participants, complete, any_value, strict=True)
                        if a and not ok)
        return y[complete], kept, dropped


def _as_records(data: Any) -> list[Mapping[str, Any]]:
    if hasattr(data, "to_dict") and hasattr(data, "columns"):
        missing = [c for c in COLUMNS if c not in list(data.columns)]
        if missing:
            raise StatsError(f"DataFrame lacks column(s) {missing}; need {list(COLUMNS)}")
        recs: list[Mapping[str, Any]] = data[list(COLUMNS)].to_dict("records")
        return recs
    return list(data)


def _order(found: Sequence[str], wanted: Sequence[str] | None, what: str) -> list[str]:
    first = list(dict.fromkeys(found))
    if wanted is None:
        return first
    unknown = [w for w in wanted if w not in set(first)]
    if unknown:
        raise StatsError(f"unknown {what}(s) {unknown}; the data have {first}")
    return list(dict.fromkeys(wanted))


def build_table(records: Any, metrics: Sequence[str] | None = None,
                conditions: Sequence[str] | None = None) -> LongTable:
    """Pivot long records into a :class:`LongTable` (duplicates averaged, NaN = missing).

    ``metrics``/``conditions`` select and order; records of other metrics/conditions are ignored.
    """
    recs = _as_records(records)
    if not recs:
        raise StatsError("no records")
    try:
        part = [str(r["participant"]) for r in recs]
        cond = [str(r["condition"]) for r in recs]
        met = [str(r["metric"]) for r in recs]
        val = np.array([np.nan if r["value"] is None else float(r["value"]) for r in recs])
    except KeyError as exc:
        raise StatsError(f"record lacks field {exc}; need {list(COLUMNS)}") from None
    except (TypeError, ValueError) as exc:
        raise StatsError(f"non-numeric value: {exc}") from None
    m_order = _order(met, metrics, "metric")
    c_order = _order(cond, conditions, "condition")
    p_order = list(dict.fromkeys(part))
    m_idx = {m: i for i, m in enumerate(m_order)}
    c_idx = {c: i for i, c in enumerate(c_order)}
    p_idx = {p: i for i, p in enumerate(p_order)}
    keep = np.array([m in m_idx and c in c_idx for m, c in zip(met, cond, strict=True)]) \
        & ~np.isnan(val)
    mi = np.array([m_idx.get(m, -1) for m in met])[keep]
    ci = np.array([c_idx.get(c, -1) for c in cond])[keep]
    pi = np.array([p_idx[p] for p in part])[keep]
    shape = (len(m_order), len(p_order), len(c_order))
    sums = np.zeros(shape)
    counts = np.zeros(shape)
    np.add.at(sums, (mi, pi, ci), val[keep])
    np.add.at(counts, (mi, pi, ci), 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cube = np.where(counts > 0, sums / np.maximum(counts, 1.0), np.nan)
    return LongTable(tuple(p_order), tuple(c_order), tuple(m_order), cube,
                     int(np.sum(np.maximum(counts - 1.0, 0.0))))


def load_records_csv(path: str | Path) -> list[dict[str, Any]]:
    """Read a long CSV with columns participant, condition, metric, value."""
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise StatsError(f"{path}: missing column(s) {missing}")
        return [{"participant": r["participant"], "condition": r["condition"],
                 "metric": r["metric"],
                 "value": float(r["value"]) if r["value"] not in ("", "NA", "nan") else None}
                for r in reader]


# -- results -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Sphericity:
    """Mauchly's test and the epsilon corrections (k - 1 = d contrasts).

    With 2 conditions sphericity holds trivially: W = 1, chi2 = 0, df = 0, p = 1, epsilons 1
    (pingouin reports W = NaN there)."""

    w: float
    chi2: float
    df: int
    p: float
    p_first_order: float
    eps_gg: float
    eps_hf: float
    eps_lb: float

    def violated(self, alpha: float = 0.05) -> bool:
        """Mauchly p < alpha; a test that is not estimable (p NaN) counts as violated, so the
        conservative Greenhouse-Geisser correction is applied."""
        return not self.p >= alpha


@dataclass(frozen=True)
class RMAnova:
    """One-way repeated-measures ANOVA (n participants x k conditions, complete cases)."""

    n: int
    k: int
    ss_effect: float
    ss_subjects: float
    ss_error: float
    df1: int
    df2: int
    ms_effect: float
    ms_error: float
    f: float
    p: float
    np2: float
    ng2: float
    power: float
    sphericity: Sphericity
    df1_gg: float
    df2_gg: float
    p_gg: float
    power_gg: float
    df1_hf: float
    df2_hf: float
    p_hf: float
    corrected: bool
    alpha: float = 0.05

    @property
    def report_df(self) -> tuple[float, float]:
        """Degrees of freedom to report: GG-corrected iff sphericity was violated."""
        return (self.df1_gg, self.df2_gg) if self.corrected else (float(self.df1),
                                                                  float(self.df2))

    @property
    def report_p(self) -> float:
        """p to report: GG-corrected iff sphericity was violated."""
        return self.p_gg if self.corrected else self.p

    @property
    def report_power(self) -> float:
        """Observed power to report (with the reported dfs)."""
        return self.power_gg if self.corrected else self.power


@dataclass(frozen=True)
class PairedTest:
    """Paired comparison a - b: mean difference, its SE and 95 % CI, t, df, p (two-tailed),
    Cohen's dz = mean(d) / SD(d) and d_av = mean(d) / sqrt((SD_a^2 + SD_b^2) / 2) (pingouin's
    ``ttest(paired=True)`` ``cohen_d`` is |d_av|)."""

    a: str
    b: str
    n: int
    mean_diff: float
    se: float
    t: float
    df: float
    p: float
    ci_low: float
    ci_high: float
    dz: float
    d_av: float
    error_term: ErrorTerm = "paired"


@dataclass(frozen=True)
class Correlation:
    """Two-tailed Pearson correlation with the Fisher-z 95 % CI (NaN when n < 4)."""

    a: str
    b: str
    condition: str | None
    n: int
    r: float
    p: float
    ci_low: float
    ci_high: float


@dataclass(frozen=True)
class Descriptives:
    """Per-condition summary: SD with ddof 1, SE = SD / sqrt(n)."""

    condition: str
    n: int
    mean: float
    sd: float
    se: float
    median: float
    min: float
    max: float


# -- tests on arrays -----------------------------------------------------------------------------
def _matrix(y: npt.ArrayLike) -> FloatArray:
    arr = np.asarray(y, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] < 2:
        raise StatsError(f"need an (n participants, k >= 2 conditions) matrix, got {arr.shape}")
    if np.isnan(arr).any():
        raise StatsError("matrix has missing values; drop incomplete participants first")
    if arr.shape[0] < 2:
        raise StatsError(f"need at least 2 complete participants, got {arr.shape[0]}")
    return arr


def helmert_contrasts(k: int) -> FloatArray:
    """(k, k-1) orthonormal contrasts (columns orthonormal and orthogonal to the ones vector).

    Mauchly's W and the epsilons do not depend on which orthonormal basis is used."""
    j = np.arange(1, k, dtype=np.float64)
    rows = np.arange(k, dtype=np.float64)[:, None]
    c = np.where(rows < j, 1.0, np.where(rows == j, -j, 0.0))
    out: FloatArray = c / np.sqrt(j * (j + 1.0))
    return out


def sphericity(y: npt.ArrayLike) -> Sphericity:
    """Mauchly's test of sphericity and the GG / HF / lower-bound epsilons of a complete
    (n, k) matrix. Written with numpy because scipy/statsmodels have no Mauchly test: the
    covariance of orthonormal contrasts ``M = C' S C`` (d = k - 1), ``W = det M / (tr M / d)^d``,
    ``chi2 = -(n - 1) f ln W`` with ``f = 1 - (2d^2 + d + 2) / (6 d (n - 1))``,
    df = d(d + 1)/2 - 1, p with R's second-order term; ``eps_GG = tr(M)^2 / (d tr(M^2))``,
    ``eps_HF = min(1, (n d eps_GG - 2) / (d (n - 1 - d eps_GG)))`` (Huynh & Feldt 1976, as SPSS
    and pingouin), ``eps_LB = 1 / d``."""
    arr = _matrix(y)
    n, k = arr.shape
    d = k - 1
    if d == 1:
        return Sphericity(1.0, 0.0, 0, 1.0, 1.0, 1.0, 1.0, 1.0)
    c = helmert_contrasts(k)
    m = c.T @ np.cov(arr, rowvar=False, ddof=1) @ c
    tr = float(np.trace(m))
    if tr <= 0.0:
        raise DegenerateDataError("no within-participant variance: sphericity undefined")
    eps_gg = min(tr**2 / (d * float(np.trace(m @ m))), 1.0)
    den = d * (n - 1 - d * eps_gg)
    eps_hf = min((n * d * eps_gg - 2.0) / den, 1.0) if den > 0 else 1.0
    sign, logdet = np.linalg.slogdet(m)
    log_w = float(logdet) - d * math.log(tr / d) if sign > 0 else -math.inf
    dfr = n - 1
    fac = 1.0 - (2 * d**2 + d + 2) / (6.0 * d * dfr)
    if fac <= 0.0:
        # Too few participants for Mauchly's chi-square approximation (e.g. n = 2, k = 3: the
        # correction factor is 0). The test is not estimable (chi2, p = NaN; the report says
        # so); the epsilons above still are, and the corrected ANOVA uses them.
        nan = math.nan
        return Sphericity(w=math.exp(log_w), chi2=nan, df=d * (d + 1) // 2 - 1, p=nan,
                          p_first_order=nan, eps_gg=eps_gg, eps_hf=eps_hf, eps_lb=1.0 / d)
    w2 = ((d + 2) * (d - 1) * (d - 2) * (2 * d**3 + 6 * d**2 + 3 * k + 2)
          / (288.0 * (dfr * d * fac) ** 2))
    chi2 = -dfr * fac * log_w
    df = d * (d + 1) // 2 - 1
    p1 = float(sps.chi2.sf(chi2, df))
    p2 = float(sps.chi2.sf(chi2, df + 4))
    return Sphericity(w=math.exp(log_w), chi2=chi2, df=df, p=p1 + w2 * (p2 - p1),
                      p_first_order=p1, eps_gg=eps_gg, eps_hf=eps_hf, eps_lb=1.0 / d)


def _ncf_sf(x: float, df1: float, df2: float, nc: float) -> float:
    """Noncentral F survival function; scipy's ``ncf.sf`` returns garbage (-0.95) at nc = 0
    exactly, where the distribution is the central F."""
    if nc <= 0.0:
        return float(sps.f.sf(x, df1, df2))
    return float(np.clip(sps.ncf.sf(x, df1, df2, nc), 0.0, 1.0))


def observed_power(f: float, df1: float, df2: float, alpha: float = 0.05) -> float:
    """SPSS "observed power" of an F test: noncentral F with lambda = F * df1 beyond the
    central F's 1 - alpha quantile (dfs may be fractional, e.g. GG-corrected)."""
    return _ncf_sf(float(sps.f.ppf(1.0 - alpha, df1, df2)), df1, df2, f * df1)


def power_rm_anova(eta_squared: float, m: int, n: int, alpha: float = 0.05, corr: float = 0.5,
                   epsilon: float = 1.0) -> float:
    """A-priori power of a one-way RM ANOVA, the G*Power formula pingouin's
    ``power_rm_anova`` uses: f^2 = eta^2 / (1 - eta^2), lambda = f^2 n m eps / (1 - corr),
    df1 = (m - 1) eps, df2 = (n - 1) df1. ``corr`` is the mean correlation between measures."""
    if not (0.0 < epsilon <= 1.0 and -1.0 < corr < 1.0 and m > 1 and n > 1):
        raise StatsError("power_rm_anova: need 0 < epsilon <= 1, -1 < corr < 1, m > 1, n > 1")
    eta = abs(eta_squared)
    f_sq = eta / (1.0 - eta)
    df1 = (m - 1) * epsilon
    df2 = (n - 1) * df1
    nc = f_sq * n * m * epsilon / (1.0 - corr)
    return _ncf_sf(float(sps.f.ppf(1.0 - alpha, df1, df2)), df1, df2, nc)


def rm_anova(y: npt.ArrayLike, alpha: float = 0.05) -> RMAnova:
    """One-way repeated-measures ANOVA of a complete (n, k) matrix (rows participants).

    SS_effect = n sum_j (mean_j - grand)^2, SS_subjects = k sum_i (mean_i - grand)^2,
    SS_error = SS_total - SS_effect - SS_subjects; F = MS_effect / MS_error with df1 = k - 1,
    df2 = (k - 1)(n - 1). GG/HF corrections multiply both dfs by epsilon (each at least 1, as
    pingouin); ``corrected`` iff k >= 3 and Mauchly p < alpha.

    Raises DegenerateDataError when there is no residual variance (e.g. constant data), since
    F and every p-value are then undefined.
    """
    arr = _matrix(y)
    n, k = arr.shape
    grand = float(arr.mean())
    ss_total = float(np.sum((arr - grand) ** 2))
    ss_effect = n * float(np.sum((arr.mean(axis=0) - grand) ** 2))
    ss_subjects = k * float(np.sum((arr.mean(axis=1) - grand) ** 2))
    ss_error = ss_total - ss_effect - ss_subjects
    scale = max(ss_total, float(np.sum(arr**2)), 1e-300)
    if ss_error <= 1e-12 * scale:
        what = ("all values are equal" if ss_total <= 1e-12 * scale
                else "every participant differs between conditions by the same amounts")
        raise DegenerateDataError(f"no residual variance ({what}): the F test is undefined")
    df1 = k - 1
    df2 = df1 * (n - 1)
    ms_effect, ms_error = ss_effect / df1, ss_error / df2
    f = ms_effect / ms_error
    sph = sphericity(arr)

    def corrected_p(eps: float) -> tuple[float, float, float]:
        d1, d2 = max(df1 * eps, 1.0), max(df2 * eps, 1.0)
        return d1, d2, float(sps.f.sf(f, d1, d2))

    d1_gg, d2_gg, p_gg = corrected_p(sph.eps_gg)
    d1_hf, d2_hf, p_hf = corrected_p(sph.eps_hf)
    return RMAnova(
        n=n, k=k, ss_effect=ss_effect, ss_subjects=ss_subjects, ss_error=ss_error, df1=df1,
        df2=df2, ms_effect=ms_effect, ms_error=ms_error, f=f, p=float(sps.f.sf(f, df1, df2)),
        np2=ss_effect / (ss_effect + ss_error),
        ng2=ss_effect / (ss_effect + ss_subjects + ss_error),
        power=observed_power(f, df1, df2, alpha), sphericity=sph, df1_gg=d1_gg, df2_gg=d2_gg,
        p_gg=p_gg, power_gg=observed_power(f, d1_gg, d2_gg, alpha), df1_hf=d1_hf, df2_hf=d2_hf,
        p_hf=p_hf, corrected=k >= 3 and sph.violated(alpha), alpha=alpha)


def pairwise_lsd(y: npt.ArrayLike, conditions: Sequence[str],
                 error_term: ErrorTerm = "paired") -> list[PairedTest]:
    """Fisher LSD: unadjusted comparisons of every condition pair (i < j in the given order).

    ``paired`` (default, = SPSS's LSD pairwise comparisons for a within-subject factor and
    pingouin's ``pairwise_tests``): a paired t-test per pair (``scipy.stats.ttest_rel``), SE
    from that pair's differences, df = n - 1. ``pooled``: the textbook LSD with the ANOVA's
    MS_error, SE = sqrt(2 MS_error / n), df = (k - 1)(n - 1).
    """
    arr = _matrix(y)
    n, k = arr.shape
    if len(conditions) != k:
        raise StatsError(f"{len(conditions)} condition names for {k} columns")
    pairs = list(combinations(range(k), 2))
    ia = np.array([p[0] for p in pairs])
    ib = np.array([p[1] for p in pairs])
    diff = arr[:, ia] - arr[:, ib]
    md = diff.mean(axis=0)
    sd_d = diff.std(axis=0, ddof=1)
    sds = arr.std(axis=0, ddof=1)
    # constant differences (to rounding): t is undefined -> NaN, reported as such
    ok = sd_d > 1e-12 * np.maximum(np.abs(arr[:, ia]).max(axis=0), 1e-300)
    with np.errstate(divide="ignore", invalid="ignore"):
        dz = np.where(ok, md / sd_d, np.nan)
        d_av = md / np.sqrt((sds[ia] ** 2 + sds[ib] ** 2) / 2.0)
        if error_term == "paired":
            t = np.full(len(pairs), np.nan)
            p = np.full(len(pairs), np.nan)
            if ok.any():
                res = sps.ttest_rel(arr[:, ia[ok]], arr[:, ib[ok]], axis=0)
                t[ok] = res.statistic
                p[ok] = res.pvalue
            se = sd_d / math.sqrt(n)
            df = float(n - 1)
        else:
            ms_error = rm_anova(arr).ms_error
            se = np.full(len(pairs), math.sqrt(2.0 * ms_error / n))
            df = float((k - 1) * (n - 1))
            t = md / se
            p = 2.0 * sps.t.sf(np.abs(t), df)
    half = sps.t.ppf(0.975, df) * se
    return [PairedTest(a=conditions[i], b=conditions[j], n=n, mean_diff=float(md[q]),
                       se=float(se[q]), t=float(t[q]), df=df, p=float(p[q]),
                       ci_low=float(md[q] - half[q]), ci_high=float(md[q] + half[q]),
                       dz=float(dz[q]), d_av=float(d_av[q]), error_term=error_term)
            for q, (i, j) in enumerate(pairs)]


def paired_ttest(x: npt.ArrayLike, y: npt.ArrayLike, a: str = "a", b: str = "b") -> PairedTest:
    """Two-tailed paired t-test of x - y (``scipy.stats.ttest_rel``) with CI and effect sizes.

    Raises DegenerateDataError when every difference is identical (t undefined)."""
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if xa.shape != ya.shape or xa.ndim != 1:
        raise StatsError("paired_ttest needs two 1-D arrays of equal length")
    d = xa - ya
    if d.size < 2 or np.ptp(d) == 0.0:
        raise DegenerateDataError("all paired differences are equal: the t-test is undefined")
    return pairwise_lsd(np.column_stack([xa, ya]), (a, b))[0]


def pearson(x: npt.ArrayLike, y: npt.ArrayLike, a: str = "x", b: str = "y",
            condition: str | None = None) -> Correlation:
    """Two-tailed Pearson r (``scipy.stats.pearsonr``) with the Fisher-z 95 % CI
    ``tanh(atanh r +- z_.975 / sqrt(n - 3))``. Pairs with a NaN are dropped."""
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    ok = ~(np.isnan(xa) | np.isnan(ya))
    xa, ya = xa[ok], ya[ok]
    n = int(xa.size)
    if n < 3:
        raise StatsError(f"correlation {a} ~ {b}: need at least 3 complete pairs, got {n}")
    if np.ptp(xa) == 0.0 or np.ptp(ya) == 0.0:
        raise DegenerateDataError(f"correlation {a} ~ {b}: a variable is constant")
    res = sps.pearsonr(xa, ya)
    r = float(np.clip(res.statistic, -1.0, 1.0))
    if n > 3 and abs(r) < 1.0:
        ci = res.confidence_interval(0.95)
        lo, hi = float(ci.low), float(ci.high)
    else:
        lo = hi = (r if abs(r) == 1.0 else math.nan)
    return Correlation(a=a, b=b, condition=condition, n=n, r=r, p=float(res.pvalue),
                       ci_low=lo, ci_high=hi)


def describe(x: npt.ArrayLike, condition: str = "") -> Descriptives:
    """n, mean, SD (ddof 1), SE, median, min, max of one condition's values."""
    arr = np.asarray(x, dtype=np.float64)
    n = int(arr.size)
    if n == 0:
        nan = math.nan
        return Descriptives(condition, 0, nan, nan, nan, nan, nan, nan)
    sd = float(arr.std(ddof=1)) if n > 1 else math.nan
    return Descriptives(condition=condition, n=n, mean=float(arr.mean()), sd=sd,
                        se=sd / math.sqrt(n), median=float(np.median(arr)), min=float(arr.min()),
                        max=float(arr.max()))


# -- whole study ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class MetricAnalysis:
    """Everything about one metric. ``anova`` is None (and ``error`` says why) when the test is
    undefined; ``ttest`` is the paired t-test when there are exactly two conditions.
    ``values[i][j]``: participant ``participants[i]`` in condition ``conditions[j]`` (the
    complete cases every test used)."""

    metric: str
    conditions: tuple[str, ...]
    participants: tuple[str, ...]
    dropped: tuple[str, ...]
    values: tuple[tuple[float, ...], ...]
    descriptives: tuple[Descriptives, ...]
    anova: RMAnova | None
    pairwise: tuple[PairedTest, ...]
    ttest: PairedTest | None
    notes: tuple[str, ...] = ()
    error: str | None = None


@dataclass(frozen=True)
class StudyAnalysis:
    """The analysis of a study: one :class:`MetricAnalysis` per metric plus correlations."""

    conditions: tuple[str, ...]
    metrics: tuple[MetricAnalysis, ...]
    correlations: tuple[Correlation, ...] = ()
    alpha: float = 0.05
    notes: tuple[str, ...] = field(default_factory=tuple)

    def metric(self, name: str) -> MetricAnalysis:
        """The analysis of metric ``name``."""
        for m in self.metrics:
            if m.metric == name:
                return m
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (NaN/inf -> None), the JSON payload."""
        out: dict[str, Any] = _clean(asdict(self))
        for m_out, m in zip(out["metrics"], self.metrics, strict=True):
            if m.anova is not None:
                df1, df2 = m.anova.report_df
                m_out["anova"].update(report_df1=df1, report_df2=df2,
                                      report_p=_num(m.anova.report_p),
                                      report_power=_num(m.anova.report_power))
        return out

    def to_json(self, indent: int | None = 1) -> str:
        """Strict JSON (no NaN tokens) of :meth:`to_dict`."""
        return json.dumps(self.to_dict(), indent=indent, allow_nan=False)

    def summary_rows(self) -> list[dict[str, Any]]:
        """One flat row per metric: the ANOVA fields and mean/SD/SE/n per condition."""
        rows: list[dict[str, Any]] = []
        for m in self.metrics:
            row: dict[str, Any] = {"metric": m.metric, "n": len(m.participants),
                                   "dropped": " ".join(m.dropped)}
            a = m.anova
            row.update({
                "F": a.f if a else None, "df1": a.df1 if a else None,
                "df2": a.df2 if a else None, "p": a.p if a else None,
                "gg_corrected": a.corrected if a else None,
                "df1_gg": a.df1_gg if a else None, "df2_gg": a.df2_gg if a else None,
                "p_gg": a.p_gg if a else None,
                "eps_gg": a.sphericity.eps_gg if a else None,
                "eps_hf": a.sphericity.eps_hf if a else None,
                "p_hf": a.p_hf if a else None,
                "mauchly_w": a.sphericity.w if a else None,
                "mauchly_chi2": a.sphericity.chi2 if a else None,
                "mauchly_df": a.sphericity.df if a else None,
                "mauchly_p": a.sphericity.p if a else None,
                "np2": a.np2 if a else None, "ng2": a.ng2 if a else None,
                "power": a.power if a else None, "power_gg": a.power_gg if a else None,
                "error": m.error or ""})
            for dsc in m.descriptives:
                c = dsc.condition
                row.update({f"n_{c}": dsc.n, f"mean_{c}": dsc.mean, f"sd_{c}": dsc.sd,
                            f"se_{c}": dsc.se})
            rows.append(row)
        return rows

    def to_csv(self, path: str | Path | None = None) -> str:
        """The summary table (:meth:`summary_rows`) as CSV; written to ``path`` if given."""
        rows = self.summary_rows()
        buf = io.StringIO()
        # metrics compared over different conditions have different columns: take them all
        names = list(dict.fromkeys(k for r in rows for k in r)) if rows else ["metric"]
        writer = csv.DictWriter(buf, fieldnames=names, restval="", lineterminator="\n")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if v is None else (repr(v) if isinstance(v, float) else v))
                             for k, v in r.items()})
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text

    def pairwise_csv(self, path: str | Path | None = None) -> str:
        """Every pairwise comparison (one row each) as CSV; written to ``path`` if given."""
        buf = io.StringIO()
        names = ["metric", *PairedTest.__dataclass_fields__]
        writer = csv.DictWriter(buf, fieldnames=names, lineterminator="\n")
        writer.writeheader()
        for m in self.metrics:
            for pt in m.pairwise:
                writer.writerow({"metric": m.metric, **asdict(pt)})
        text = buf.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text

    def to_markdown(self, effect_size: EffectSize = "np2") -> str:
        """Tables in the layout of the original papers (see :mod:`ocu_server.experiment.report`
        for the formatting rules): the main table, then sphericity, pairwise comparisons and
        correlations."""
        from ocu_server.experiment.report import markdown_tables

        return markdown_tables(self, effect_size)


def _num(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, np.generic):
        return _num(v.item())
    return v


def _clean(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    return _num(obj)


def analyze_metric(table: LongTable, metric: str, alpha: float = 0.05,
                   error_term: ErrorTerm = "paired",
                   conditions: Sequence[str] | None = None) -> MetricAnalysis:
    """ANOVA, pairwise LSD tests, paired t-test (k = 2) and descriptives of one metric, over
    ``conditions`` (default: all of the table's)."""
    conds = table.conditions if conditions is None else tuple(
        c for c in table.conditions if c in set(conditions))
    y, kept, dropped = table.wide(metric, conds)
    notes: list[str] = []
    if dropped:
        notes.append(f"dropped {len(dropped)} participant(s) with missing conditions: "
                     + ", ".join(dropped))
    desc = tuple(describe(y[:, j], c) for j, c in enumerate(conds))
    base: dict[str, Any] = {"metric": metric, "conditions": conds, "participants": kept,
                            "dropped": dropped, "descriptives": desc,
                            "values": tuple(tuple(float(v) for v in row) for row in y)}
    if len(conds) == 2:
        notes.append("2 conditions: sphericity holds trivially (epsilon = 1); "
                     "F = t^2 of the paired t-test")
    try:
        anova = rm_anova(y, alpha)
    except StatsError as exc:
        return MetricAnalysis(**base, anova=None, pairwise=(), ttest=None,
                              notes=(*notes, str(exc)), error=str(exc))
    if anova.corrected:
        mp = anova.sphericity.p
        notes.append(f"sphericity violated (Mauchly p = {mp:.3g}): Greenhouse-Geisser corrected"
                     if not math.isnan(mp) else "Mauchly's test not estimable (too few "
                     "participants): Greenhouse-Geisser corrected")
    pairs = tuple(pairwise_lsd(y, conds, error_term))
    notes.extend(f"{pt.a} - {pt.b}: every participant differs by the same amount; "
                 "t undefined" for pt in pairs if math.isnan(pt.t))
    return MetricAnalysis(**base, anova=anova, pairwise=pairs,
                          ttest=pairs[0] if len(conds) == 2 else None, notes=tuple(notes))


def correlate(table: LongTable, a: str, b: str, condition: str | None = None) -> Correlation:
    """Pearson r between metrics a and b over participants: within one condition, or pooled
    over every (participant, condition) cell when ``condition`` is None (cells are then not
    independent — the papers' pooled correlations share that caveat)."""
    va = table.values[table.metrics.index(a)]
    vb = table.values[table.metrics.index(b)]
    if condition is not None:
        j = table.conditions.index(condition)
        va, vb = va[:, j], vb[:, j]
    return pearson(va.ravel(), vb.ravel(), a, b, condition)


def analyze(records: Any, metrics: Sequence[str] | None = None,
            conditions: Sequence[str] | None = None, *,
            correlations: Iterable[tuple[str, str]] = (), per_condition: bool = True,
            alpha: float = 0.05, error_term: ErrorTerm = "paired",
            metric_conditions: Mapping[str, Sequence[str]] | None = None) -> StudyAnalysis:
    """Analyse a study (records or a long DataFrame) metric by metric.

    ``metric_conditions``: metric -> the conditions it is compared over (e.g. the drive
    conditions only, leaving the task-only baseline to the secondary-task metrics); metrics
    not in it use every condition.
    ``correlations``: metric pairs to correlate (pooled, plus within each condition if
    ``per_condition``). Undefined tests do not abort the study: the metric gets ``error``.
    """
    table = build_table(records, metrics, conditions)
    for a, b in correlations:
        for name in (a, b):
            if name not in table.metrics:
                raise StatsError(f"correlation metric {name!r} not in {list(table.metrics)}")
    if len(table.conditions) < 2:
        raise StatsError(f"need at least 2 conditions, got {list(table.conditions)}")
    notes: list[str] = []
    if table.n_duplicates:
        notes.append(f"{table.n_duplicates} duplicate record(s) averaged per "
                     "(participant, condition, metric)")
    per = metric_conditions or {}
    for m, cs in per.items():
        unknown = [c for c in cs if c not in table.conditions]
        if m in table.metrics and unknown:
            raise StatsError(f"metric {m!r}: unknown condition(s) {unknown}")
    results = tuple(analyze_metric(table, m, alpha, error_term, per.get(m))
                    for m in table.metrics)
    cors: list[Correlation] = []
    for a, b in correlations:
        for cond in (None, *(table.conditions if per_condition else ())):
            try:
                cors.append(correlate(table, a, b, cond))
            except StatsError as exc:
                notes.append(str(exc) + ("" if cond is None else f" (condition {cond})"))
    return StudyAnalysis(conditions=table.conditions, metrics=results,
                         correlations=tuple(cors), alpha=alpha, notes=tuple(notes))
