"""Median per-call cost of the statistics, plots and report on the committed test study
(16 participants x 3 conditions x 4 metrics, ``tests/data/stats_study.csv``).

Run: ``.venv/bin/python benchmarks/bench_stats.py`` (from the repository root).
"""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocu_server.experiment.plots import save_metric_plot  # noqa: E402
from ocu_server.experiment.report import write_report  # noqa: E402
from ocu_server.experiment.stats import (  # noqa: E402
    analyze,
    build_table,
    load_records_csv,
    pairwise_lsd,
    rm_anova,
)


def median_ms(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    """Median over ``repeats`` runs of the mean per-call time (ms) of n calls."""
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n * 1e3)
    return statistics.median(runs)


def main() -> None:
    recs = load_records_csv(ROOT / "tests" / "data" / "stats_study.csv")
    conds = ["HI", "MI", "RI"]
    y, _, _ = build_table(recs, ["completion_time"], conds).wide("completion_time")
    res = analyze(recs, conditions=conds, correlations=[("completion_time", "nasa_tlx")])
    m = res.metric("completion_time")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        rows = [
            ("rm_anova (16 x 3, incl. Mauchly, GG/HF, power)", median_ms(lambda: rm_anova(y), 200)),
            ("pairwise_lsd (3 pairs)", median_ms(lambda: pairwise_lsd(y, conds), 200)),
            ("analyze (192 records, 4 metrics, 1 correlation x 4)",
             median_ms(lambda: analyze(recs, conditions=conds,
                                       correlations=[("completion_time", "nasa_tlx")]), 20)),
            ("to_markdown + to_csv + to_json",
             median_ms(lambda: (res.to_markdown(), res.to_csv(), res.to_json()), 50)),
            ("one metric plot, PNG + SVG",
             median_ms(lambda: save_metric_plot(m, out / "ct", np.random.default_rng(0)), 3, 3)),
            ("write_report (4 metrics, all files)",
             median_ms(lambda: write_report(res, out / "rep"), 1, 3)),
        ]
    for name, ms in rows:
        print(f"{name:58s} {ms:10.3f} ms")


if __name__ == "__main__":
    main()
