"""EMICS: the fuzzy (Mamdani, bang-bang) switcher of EMICS.md."""

from __future__ import annotations

from ocu_server.switching.config import EmicsConfig
from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.filtered import FilteredSwitcher
from ocu_server.switching.fuzzy import SHIPPED_FLL, FuzzyEngine


class Emics(FilteredSwitcher):
    """Fuzzy switcher: inputs ``error`` = E (m/s) and ``speed`` = the raw commanded linear
    velocity of this tick (m/s); switch iff the defuzzified ``change_LOA`` > 0.

    The rule base must have input variables ``error`` and ``speed`` and one output.
    """

    kind = "emics"

    def __init__(self, config: EmicsConfig | None = None,
                 engine: FuzzyEngine | None = None) -> None:
        cfg = config or EmicsConfig()
        self.engine = engine or FuzzyEngine.from_fll(cfg.fll_path or SHIPPED_FLL)
        if sorted(self.engine.input_names) != ["error", "speed"]:
            raise ValueError(f"fll_path: rule base inputs must be 'error' and 'speed', got "
                             f"{self.engine.input_names}")
        super().__init__(cfg)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "engine"):
            self.engine.restart()

    def _decide(self, e: float, cmd_v: float) -> SwitchDecision:
        ev = self.engine.evaluate_detailed(error=self._ema, speed=cmd_v)
        out = ev.output
        return SwitchDecision(
            switch=out > 0.0, error=e, error_ema=self._ema, output=out, speed=cmd_v,
            warming_up=False, locked=False, gated=False, kind="emics", tick=self._ticks,
            warmup_ticks=self._warmup_n, memberships=ev.memberships,
            rule_activations=ev.rule_activations)
