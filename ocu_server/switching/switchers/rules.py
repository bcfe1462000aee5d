"""First-activation rule-base switchers (CA, HierEMICS): EMICS's filter + a richer rule base.

The filter, warm-up, gating and lockout are EMICS's (``switching/filtered.py``); only the rule
block changes (FOLLOWUPS.md section 1). Under First activation the decision is crisp: switch iff
the first rule with a nonzero degree concludes ``change`` (output +0.995).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import ClassVar

from pydantic import Field

from ocu_server.switching.config import _FilterConfig
from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.filtered import FilteredSwitcher
from ocu_server.switching.fuzzy import FuzzyEngine
from ocu_server.switching.loa import Loa
from ocu_server.switching.switchers.base import SwitcherInput

HERE = Path(__file__).parent


class RuleSwitcherConfig(_FilterConfig):
    """EMICS's filter parameters plus the rule base. ``gate_on_goal`` False reproduces the
    original HierEMICS/NEMICS code's ``if (mi_active_ = 1)`` assignment bug (always on)."""

    fll_path: Path | None = Field(None, description="FLL rule base; None = the shipped one")


class RuleSwitcher(FilteredSwitcher):
    """A FilteredSwitcher evaluating an FLL rule base with extra inputs.

    Subclasses set ``kind``, ``shipped_fll``, ``inputs`` (FLL names, checked) and
    ``explanations`` (one "why" text per rule, formatted with the inputs)."""

    shipped_fll: ClassVar[Path]
    inputs: ClassVar[tuple[str, ...]]
    explanations: ClassVar[tuple[str, ...]]

    def __init__(self, config: RuleSwitcherConfig | None = None) -> None:
        cfg = config or RuleSwitcherConfig()
        self.engine = FuzzyEngine.from_fll(cfg.fll_path or self.shipped_fll)
        if sorted(self.engine.input_names) != sorted(self.inputs):
            raise ValueError(f"fll_path: rule base inputs must be {sorted(self.inputs)}, got "
                             f"{sorted(self.engine.input_names)}")
        self._inp = SwitcherInput(0.0, 0.0, 0.0, False, Loa.TELEOPERATION)
        super().__init__(cfg)

    def step(self, inp: SwitcherInput) -> SwitchDecision:
        self._inp = inp
        return self.update(inp.expert_v, inp.cmd_v, inp.goal_active)

    def _values(self, e: float, cmd_v: float) -> dict[str, float]:
        inp = self._inp
        vals = {"error": self._ema, "speed": cmd_v, "current_loa": float(inp.loa.code),
                "cognitive_availability": inp.availability_deg, "boir": inp.intent_max}
        return {k: vals[k] for k in self.inputs}

    def _decide(self, e: float, cmd_v: float) -> SwitchDecision:
        vals = self._values(e, cmd_v)
        ev = self.engine.evaluate_detailed(**vals)
        out = ev.output
        rule = next((i + 1 for i, fired in enumerate(ev.triggered) if fired), None)
        if rule is None:
            why = "no rule applies: no change"
        elif rule <= len(self.explanations):
            why = self.explanations[rule - 1].format(**vals, loa=self._inp.loa.value)
        else:
            why = f"rule {rule}: {self.engine.rule_texts[rule - 1]}"
        return SwitchDecision(
            switch=out > 0.0, error=e, error_ema=self._ema, output=out, speed=cmd_v,
            warming_up=False, locked=False, gated=False, kind=self.kind, tick=self._ticks,
            warmup_ticks=self._warmup_n, memberships=ev.memberships,
            rule_activations=ev.rule_activations, rule=rule, explanation=why,
            extra={k: (None if math.isnan(v) else v) for k, v in vals.items()
                   if k not in ("error", "speed")})
