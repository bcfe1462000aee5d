#!/usr/bin/env python3
"""Generate the statistics test data and pingouin golden values.

Two steps, both deterministic:

1. ``--make-data`` (run once; the outputs are committed): a seeded numpy draw of a synthetic
   within-subject study, 16 participants x 3 conditions (HI, MI, RI) x 4 metrics in the tidy
   long layout ``participant,condition,metric,value``, written to ``tests/data/stats_study.csv``.
   The means and SDs follow EMICS experiment 1 (completion time, collisions, NASA-TLX, time in
   autonomy). ``completion_time`` is built to violate sphericity: a participant "skill" factor
   loads heavily on HI only, so var(HI - MI) and var(HI - RI) >> var(MI - RI). Also writes
   ``tests/data/stats_study_missing.csv``: the same table with five cells removed (participants
   P03, P07 and P12 each lose one or two condition values), to check listwise deletion.

2. (default) golden values: a throwaway venv under the system temp directory gets ``pingouin``
   (GPL-3: used only here, as an oracle, never imported by ocu_server), and this script
   re-runs itself inside it (``--inner``) to compute, per data file and metric:
   ``rm_anova(correction=True, detailed=True)`` with ``effsize='np2'`` and ``'ng2'``,
   ``sphericity`` (W, chi2, dof, p), ``epsilon`` (gg, hf, lb),
   ``pairwise_tests(parametric=True, padjust='none', effsize='cohen_dz')``,
   ``ttest(paired=True)`` for every pair (T, dof, p, CI95 of the mean difference, cohen_d = d_av),
   two-condition ``rm_anova`` on HI vs MI, ``corr`` (Pearson, two-sided) between metric pairs
   pooled over conditions and within each condition, and ``power_rm_anova`` at a few points.
   Written to ``tests/data/stats_golden.json`` with full float precision (pingouin's own
   rounding of CI95 columns is switched off).

Usage: ``python scripts/gen_stats_golden.py [--make-data] [--out tests/data/stats_golden.json]``
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
from itertools import combinations
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data"
STUDY_CSV = DATA / "stats_study.csv"
MISSING_CSV = DATA / "stats_study_missing.csv"
GOLDEN_JSON = DATA / "stats_golden.json"
CONDITIONS = ("HI", "MI", "RI")
METRICS = ("completion_time", "collisions", "nasa_tlx", "time_in_autonomy")
CORR_PAIRS = (("completion_time", "nasa_tlx"), ("collisions", "completion_time"),
              ("time_in_autonomy", "nasa_tlx"))
SEED = 20170914
PINGOUIN = "pingouin==0.7.0"
# Cells removed for stats_study_missing.csv (participant, condition): whole-condition gaps.
MISSING_CELLS = (("P03", "RI"), ("P07", "HI"), ("P07", "MI"), ("P12", "MI"), ("P15", "RI"))


def make_data() -> None:
    """Draw the synthetic study (seeded) and write both CSV files."""
    import numpy as np

    rng = np.random.default_rng(SEED)
    n = 16
    participants = [f"P{i + 1:02d}" for i in range(n)]
    values: dict[str, np.ndarray] = {}
    # completion time (s): sphericity violated by a skill factor that only matters under HI.
    skill = rng.normal(0.0, 1.0, n)
    base = rng.normal(0.0, 10.0, n)
    ct = np.column_stack([
        418.5 + base + 34.0 * skill + rng.normal(0.0, 5.0, n),
        374.2 + base + rng.normal(0.0, 4.0, n),
        392.3 + base + rng.normal(0.0, 4.0, n),
    ])
    values["completion_time"] = ct
    # collisions (count): Poisson, experiment-1 means.
    values["collisions"] = rng.poisson([0.63, 0.38, 0.81], size=(n, 3)).astype(float)
    # NASA-TLX (0-100): participant offset plus condition means, compound symmetry.
    tlx_off = rng.normal(0.0, 9.0, n)
    values["nasa_tlx"] = np.clip(
        np.array([43.6, 33.2, 28.9]) + tlx_off[:, None] + rng.normal(0.0, 7.0, (n, 3)), 0, 100)
    # time in autonomy (%): small effect.
    aut_off = rng.normal(0.0, 6.0, n)
    values["time_in_autonomy"] = np.clip(
        np.array([57.7, 53.0, 49.1]) + aut_off[:, None] + rng.normal(0.0, 8.0, (n, 3)), 0, 100)

    rows: list[tuple[str, str, str, float]] = []
    for metric in METRICS:
        for i, p in enumerate(participants):
            for j, c in enumerate(CONDITIONS):
                v = float(values[metric][i, j])
                rows.append((p, c, metric, v if metric == "collisions" else round(v, 3)))
    _write_csv(STUDY_CSV, rows)
    drop = set(MISSING_CELLS)
    _write_csv(MISSING_CSV, [r for r in rows if (r[0], r[1]) not in drop])
    print(f"wrote {STUDY_CSV} and {MISSING_CSV} ({len(rows)} rows)")


def _write_csv(path: Path, rows: list[tuple[str, str, str, float]]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["participant", "condition", "metric", "value"])
        for r in rows:
            w.writerow([r[0], r[1], r[2], repr(r[3])])


def _f(x: Any) -> float | None:
    v = float(x)
    return None if math.isnan(v) else v


def _anova(pg: Any, df: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for eff in ("np2", "ng2"):
        aov = pg.rm_anova(data=df, dv="value", within="condition", subject="participant",
                          correction=True, detailed=True, effsize=eff)
        r0, r1 = aov.iloc[0], aov.iloc[1]
        out[eff] = _f(r0[eff])
        out.update(ss_effect=_f(r0["SS"]), ss_error=_f(r1["SS"]), df1=_f(r0["DF"]),
                   df2=_f(r1["DF"]), ms_effect=_f(r0["MS"]), ms_error=_f(r1["MS"]),
                   f=_f(r0["F"]), p=_f(r0["p_unc"]), eps_gg=_f(r0["eps"]))
        if "p_GG_corr" in aov.columns:
            out.update(p_gg=_f(r0["p_GG_corr"]), w=_f(r0["W_spher"]),
                       p_spher=_f(r0["p_spher"]))
    return out


def inner(out: Path) -> None:
    """Run inside the pingouin venv: compute every golden value and write the JSON."""
    import numpy as np
    import pandas as pd
    import pingouin as pg

    pg.options["round"] = None
    pg.options["round.column.CI95"] = None
    golden: dict[str, Any] = {"pingouin": pg.__version__, "pandas": pd.__version__,
                              "datasets": {}}
    for name, path in (("study", STUDY_CSV), ("missing", MISSING_CSV)):
        data = pd.read_csv(path, dtype={"participant": str, "condition": str, "metric": str})
        ds: dict[str, Any] = {"file": path.name, "metrics": {}, "correlations": []}
        for metric in METRICS:
            df = data[data["metric"] == metric]
            m: dict[str, Any] = {"anova": _anova(pg, df)}
            wide = df.pivot_table(index="participant", columns="condition",
                                  values="value").dropna()
            m["n"] = int(wide.shape[0])
            spher = pg.sphericity(df, dv="value", within="condition", subject="participant")
            m["sphericity"] = {"met": bool(spher[0]), "w": _f(spher[1]), "chi2": _f(spher[2]),
                               "df": _f(spher[3]), "p": _f(spher[4])}
            m["epsilon"] = {c: _f(pg.epsilon(df, dv="value", within="condition",
                                             subject="participant", correction=c))
                            for c in ("gg", "hf", "lb")}
            pw = pg.pairwise_tests(data=df, dv="value", within="condition",
                                   subject="participant", parametric=True, padjust="none",
                                   effsize="cohen_dz")
            m["pairwise"] = [{"a": str(r["A"]), "b": str(r["B"]), "t": _f(r["T"]),
                              "df": _f(r["dof"]), "p": _f(r["p_unc"]),
                              "dz": _f(r["cohen_dz"])} for _, r in pw.iterrows()]
            tt = []
            for a, b in combinations(CONDITIONS, 2):
                res = pg.ttest(wide[a].to_numpy(), wide[b].to_numpy(), paired=True)
                ci = res.at["T_test", "CI95"]
                tt.append({"a": a, "b": b, "t": _f(res.at["T_test", "T"]),
                           "df": _f(res.at["T_test", "dof"]), "p": _f(res.at["T_test", "p_val"]),
                           "ci_low": _f(ci[0]), "ci_high": _f(ci[1]),
                           "d_av": _f(res.at["T_test", "cohen_d"])})
            m["ttest"] = tt
            two = df[df["condition"].isin(["HI", "MI"])]
            m["anova_two"] = _anova(pg, two)
            eps = m["epsilon"]["gg"]
            m["power_rm_anova"] = [
                {"eta_squared": m["anova"]["np2"], "m": 3, "n": m["n"], "corr": corr,
                 "epsilon": e, "power": _f(pg.power_rm_anova(
                     eta_squared=m["anova"]["np2"], m=3, n=m["n"], corr=corr, epsilon=e))}
                for corr in (0.0, 0.5) for e in (1.0, eps)]
            ds["metrics"][metric] = m
        for a, b in CORR_PAIRS:
            wa = data[data["metric"] == a].set_index(["participant", "condition"])["value"]
            wb = data[data["metric"] == b].set_index(["participant", "condition"])["value"]
            joined = pd.concat([wa.rename("a"), wb.rename("b")], axis=1).dropna()
            for cond in (None, *CONDITIONS):
                sub = joined if cond is None else joined.xs(cond, level="condition")
                res = pg.corr(sub["a"].to_numpy(), sub["b"].to_numpy(), method="pearson")
                ci = res["CI95"].iat[0]
                ds["correlations"].append({
                    "a": a, "b": b, "condition": cond, "n": int(res["n"].iat[0]),
                    "r": _f(res["r"].iat[0]), "p": _f(res["p_val"].iat[0]),
                    "ci_low": _f(ci[0]), "ci_high": _f(ci[1]),
                    "note": "pingouin rounds the correlation CI to 6 decimals"})
        golden["datasets"][name] = ds
    golden["numpy"] = np.__version__
    out.write_text(json.dumps(golden, indent=1, sort_keys=True) + "\n")
    print(f"wrote {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--make-data", action="store_true", help="(re)draw the committed CSV files")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=GOLDEN_JSON)
    args = ap.parse_args()
    if args.inner:
        inner(args.out)
        return
    if args.make_data:
        make_data()
    venv = Path(tempfile.gettempdir()) / "ocu-pingouin-venv"
    py = venv / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        subprocess.run([str(py), "-m", "pip", "install", "-q", PINGOUIN], check=True)
    subprocess.run([str(py), str(Path(__file__).resolve()), "--inner", "--out", str(args.out)],
                   check=True)


if __name__ == "__main__":
    main()
