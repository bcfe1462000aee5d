"""Modelled NASA-TLX: deterministic, driven by what happened in the trial."""

from __future__ import annotations

import inspect
from typing import Any

from ocu_server.operators import workload
from ocu_server.operators.workload import WORKLOAD_MODEL, modelled_tlx
from ocu_server.tasks.tlx import SCALE_NAMES, parse_tlx

CALM: dict[str, Any] = {"completed": True, "duration_s": 400.0, "dual_task_time_s": 20.0,
                        "pct_teleoperation": 30.0, "noise_time_s": 10.0, "loa_switches": 4,
                        "conflicts": 0, "collisions": 0}


def _raw(m: dict[str, Any]) -> float:
    return parse_tlx(modelled_tlx(m)).score().raw


def test_more_dual_task_time_and_collisions_give_higher_workload() -> None:
    base = _raw(CALM)
    assert _raw({**CALM, "dual_task_time_s": 80.0}) > base
    assert _raw({**CALM, "collisions": 3}) > base
    assert _raw({**CALM, "noise_time_s": 60.0}) > base
    assert _raw({**CALM, "completed": False}) > base


def test_modelled_tlx_is_deterministic_and_draws_nothing() -> None:
    assert modelled_tlx(CALM) == modelled_tlx(dict(CALM))
    assert "rng" not in inspect.signature(modelled_tlx).parameters
    src = inspect.getsource(workload)
    assert "numpy" not in src and "import random" not in src and "rng" not in src
    answer = modelled_tlx(CALM)
    assert set(answer) == {"ratings"}  # no invented pairwise comparisons
    assert set(answer["ratings"]) == set(SCALE_NAMES) == set(WORKLOAD_MODEL)
    assert all(v % 5 == 0 and 0 <= v <= 100 for v in answer["ratings"].values())
