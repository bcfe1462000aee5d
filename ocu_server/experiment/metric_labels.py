"""How each study metric is shown: axis label, unit, scale and whether the baseline belongs to it.

The one place for the names figures, tables and the report print (``Completion time (s)``,
``LOA switches by EMICS``); the metric *definitions* live in :mod:`ocu_server.experiment.metrics`.
A metric missing here is shown with its name humanised and no unit (a test checks that every
metric of ``METRIC_NAMES`` has an entry).

``scale``: ``continuous`` (violin + points), ``count`` (small non-negative integers: dot plot),
``binary`` (0/1: bar of the proportion), ``percent`` (0..100 %). ``task``: a secondary-task
metric, the only kind the baseline trial (the task alone, no driving) is compared on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["METRIC_INFO", "MetricInfo", "axis_label", "metric_info", "task_metrics"]

Scale = Literal["continuous", "count", "binary", "percent"]


@dataclass(frozen=True)
class MetricInfo:
    """Display facts of one metric."""

    label: str
    unit: str = ""
    scale: Scale = "continuous"
    task: bool = False


METRIC_INFO: dict[str, MetricInfo] = {
    "completed": MetricInfo("Route completed", "% of participants", "binary"),
    "completion_time_s": MetricInfo("Completion time", "s"),
    "duration_s": MetricInfo("Trial duration", "s"),
    "collisions": MetricInfo("Collisions", "count", "count"),
    "score_s": MetricInfo("Score (time + 10 s per collision)", "s"),
    "task_count": MetricInfo("Secondary tasks", "count", "count", task=True),
    "task_time_s": MetricInfo("Secondary-task time", "s", task=True),
    "task_errors": MetricInfo("Secondary-task errors", "count", "count", task=True),
    "task_errors_total": MetricInfo("Secondary-task errors (sum over series)", "count", "count",
                                    task=True),
    "noise_time_s": MetricInfo("Time under laser noise", "s"),
    "dual_task_time_s": MetricInfo("Time driving with a secondary task open", "s"),
    "task_missed": MetricInfo("Secondary-task items missed", "count", "count", task=True),
    "floor_plan_position_error_m": MetricInfo("Floor-plan position error", "m", task=True),
    "floor_plan_path_error_m": MetricInfo("Floor-plan path error", "m", task=True),
    "pct_stop": MetricInfo("Time in stop", "%", "percent"),
    "pct_teleoperation": MetricInfo("Time in teleoperation", "%", "percent"),
    "pct_autonomy": MetricInfo("Time in autonomy", "%", "percent"),
    "loa_switches": MetricInfo("LOA switches", "count", "count"),
    "loa_switches_operator": MetricInfo("LOA switches by the operator", "count", "count"),
    "loa_switches_emics": MetricInfo("LOA switches by EMICS", "count", "count"),
    "loa_switches_system": MetricInfo("LOA switches by the system", "count", "count"),
    "conflicts": MetricInfo("Conflicts for control", "count", "count"),
    "conflicts_operator_reverts_emics": MetricInfo("Operator reverted EMICS", "count", "count"),
    "conflicts_emics_reverts_operator": MetricInfo("EMICS reverted the operator", "count",
                                                   "count"),
    "pct_shared": MetricInfo("Time in shared control", "%", "percent"),
    "proposals": MetricInfo("Switcher proposals (NEMICS)", "count", "count"),
    "proposals_accepted": MetricInfo("Proposals accepted", "count", "count"),
    "proposals_refused": MetricInfo("Proposals refused", "count", "count"),
    "proposals_timed_out": MetricInfo("Proposals timed out", "count", "count"),
    "proposals_cancelled": MetricInfo("Proposals cancelled", "count", "count"),
    "operator_offers": MetricInfo("Operator offers (NEMICS)", "count", "count"),
    "operator_offers_accepted": MetricInfo("Operator offers accepted", "count", "count"),
    "operator_offers_timed_out": MetricInfo("Operator offers timed out", "count", "count"),
    "tlx_raw": MetricInfo("NASA-TLX (raw)", "0-100"),
    "tlx_weighted": MetricInfo("NASA-TLX (weighted)", "0-100"),
}


def metric_info(metric: str) -> MetricInfo:
    """The entry of ``metric``, or its name humanised (``foo_bar`` -> ``Foo bar``)."""
    info = METRIC_INFO.get(metric)
    if info is not None:
        return info
    s = metric.replace("_", " ").strip()
    return MetricInfo(s[:1].upper() + s[1:])


def axis_label(metric: str) -> str:
    """``Completion time (s)``; no parentheses without a unit."""
    info = metric_info(metric)
    return f"{info.label} ({info.unit})" if info.unit else info.label


def task_metrics() -> frozenset[str]:
    """The secondary-task metrics (the baseline is compared on these only)."""
    return frozenset(k for k, v in METRIC_INFO.items() if v.task)
