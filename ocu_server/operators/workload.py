"""Modelled NASA-TLX of a simulated participant, from what happened in the trial.

A simulated person fills in no questionnaire, so their TLX is either **missing** or
**modelled** here from the trial's own record; it is never a random draw. The model is a
documented assumption (no published model maps these quantities to TLX ratings), built on
the NASA-TLX scale definitions (Hart & Staveland 1988) and on what multiple-resource theory
(Wickens 2002) says loads which resource: each of the six 0-100 ratings is a base plus weighted
demand terms, clipped to [0, 100] and rounded to the scale's steps of 5. Pairwise comparisons
are not modelled (the weighted TLX stays missing).

Demand terms, from the trial's metrics (:func:`ocu_server.experiment.metrics.trial_metrics`):

- ``f_dual``: fraction of the trial spent on a secondary task while a route was being driven
  (``dual_task_time_s / duration_s``) -- visual-spatial task on top of visual-manual driving;
- ``f_teleop``: fraction of the trial in teleoperation (``pct_teleoperation / 100``) -- manual
  control;
- ``f_noise``: fraction of the trial with the robot's laser degraded (``noise_time_s /
  duration_s``) -- a misbehaving robot to watch;
- ``switch_rate``: LOA changes per minute (``loa_switches / (duration_s / 60)``), and
  ``conflicts`` (reverts of the other agent's switch);
- ``collisions``; ``failed`` = 1 if the route was not completed.

The coefficients are :data:`WORKLOAD_MODEL` (all "assumption" in ``docs/operators.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from ocu_server.tasks.tlx import SCALE_NAMES

__all__ = ["WORKLOAD_MODEL", "demand_terms", "modelled_tlx"]

WORKLOAD_MODEL: dict[str, dict[str, float]] = {
    # scale: {"base": rating with no demand, term: rating points per unit of the term}
    "mental": {"base": 20.0, "f_dual": 120.0, "f_noise": 40.0, "switch_rate": 4.0},
    "physical": {"base": 10.0, "f_teleop": 30.0},
    "temporal": {"base": 20.0, "f_dual": 80.0, "switch_rate": 4.0},
    "performance": {"base": 15.0, "collisions": 10.0, "failed": 40.0},
    "effort": {"base": 20.0, "f_dual": 80.0, "f_teleop": 30.0, "f_noise": 20.0},
    "frustration": {"base": 10.0, "collisions": 10.0, "f_noise": 40.0, "conflicts": 5.0},
}
"""Base and per-term weights of each TLX scale (rating points; see the module docstring)."""


def _num(m: Mapping[str, Any], key: str) -> float:
    v = m.get(key)
    return float(v) if isinstance(v, int | float) and math.isfinite(float(v)) else 0.0


def demand_terms(metrics: Mapping[str, Any]) -> dict[str, float]:
    """The model's inputs (see the module docstring) from a trial's metrics."""
    dur = _num(metrics, "duration_s")
    if dur <= 0.0:
        dur = 1.0
    return {"f_dual": min(1.0, _num(metrics, "dual_task_time_s") / dur),
            "f_teleop": min(1.0, _num(metrics, "pct_teleoperation") / 100.0),
            "f_noise": min(1.0, _num(metrics, "noise_time_s") / dur),
            "switch_rate": _num(metrics, "loa_switches") / (dur / 60.0),
            "conflicts": _num(metrics, "conflicts"),
            "collisions": _num(metrics, "collisions"),
            "failed": 0.0 if metrics.get("completed") else 1.0}


def modelled_tlx(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """A TLX answer (ratings only, steps of 5) modelled from a trial's metrics; deterministic:
    the same trial always gets the same ratings."""
    terms = demand_terms(metrics)
    ratings: dict[str, int] = {}
    for scale in SCALE_NAMES:
        w = WORKLOAD_MODEL[scale]
        x = w["base"] + sum(coef * terms[k] for k, coef in w.items() if k != "base")
        ratings[scale] = int(min(100, max(0, 5 * round(x / 5.0))))
    return {"ratings": ratings}
