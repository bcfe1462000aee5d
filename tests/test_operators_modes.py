"""The human model behaves the same in HI, MI and RI: MI differs from HI only through EMICS
acting on the same neglect, RI only through the operator's fewer permissions."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from ocu_server.arena import Arena, load_arena
from ocu_server.operators.human import HumanOperator
from ocu_server.operators.params import OperatorParams
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import Event, OperatorInput

# A person who lets go of the stick for the task and does not delegate: the neglect EMICS sees.
PERSON = OperatorParams.model_validate({
    "switching": {"preferred_loa": "teleoperation", "delegate_for_tasks": False},
    "attention": {"items_per_series": 4, "drive_during_task": False},
    "exploration": {"detour_rate_per_min": 0.0}})


def _run(arena: Arena, mode: str, switcher: str, seed: int = 4, until_s: float = 40.0
         ) -> tuple[list[dict[str, Any]], list[OperatorInput], dict[str, Any]]:
    trial = Trial(arena, TrialConfig(mode=mode, switcher=switcher, max_time_s=until_s), seed)
    op = HumanOperator(arena, PERSON, np.random.default_rng(seed))
    events: list[Event] = []
    inputs: list[OperatorInput] = []
    while not trial.ended:
        if abs(trial.t - 3.0) < 1e-9:
            trial.trigger_task("mental_rotation")
        inp = op.act(trial.snapshot(), events)
        inputs.append(inp)
        events = trial.step(inp)
    summary = {k: v for k, v in trial.summary().items() if k not in ("mode", "switcher")}
    return [e.to_dict() for e in trial.events], inputs, summary


def test_hi_and_mi_are_identical_when_emics_cannot_fire() -> None:
    arena = load_arena("training")
    hi = _run(arena, "hi", "none")
    mi_no_emics = _run(arena, "mi", "none")
    assert hi == mi_no_emics  # same person, same seed: bit-identical trial and inputs
    mi = _run(arena, "mi", "fuzzy")
    emics = [e for e in mi[0] if e["type"] == "loa_changed" and e["initiator"] == "emics"]
    assert emics, "EMICS acts on the neglect (stick released for the task)"
    assert mi[2] != hi[2]
    # up to EMICS's first switch, the MI trial is the HI trial
    t0 = emics[0]["t"]
    n = sum(1 for e in hi[0] if e["t"] < t0)
    assert [e for e in mi[0] if e["t"] < t0] == hi[0][:n]


def test_operator_model_branches_on_mode_only_through_permissions() -> None:
    src = Path(__file__).parents[1] / "ocu_server" / "operators" / "human.py"
    uses = [line.strip() for line in src.read_text().splitlines()
            if re.search(r"\.mode\b", line)]
    assert uses and all("policy_for(state.mode)" in u for u in uses), uses
