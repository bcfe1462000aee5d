"""The threshold switcher (the paper's first, rejected design): switch when E > threshold."""

from __future__ import annotations

from ocu_server.switching.config import ThresholdConfig
from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.filtered import FilteredSwitcher


class ThresholdSwitcher(FilteredSwitcher):
    """Same filter/warm-up/lockout as EMICS; ``output`` = E - threshold (m/s)."""

    kind = "threshold"

    def __init__(self, config: ThresholdConfig | None = None) -> None:
        self.threshold_config = config or ThresholdConfig()
        super().__init__(self.threshold_config)

    def _threshold(self) -> float:
        return self.threshold_config.threshold

    def _decide(self, e: float, cmd_v: float) -> SwitchDecision:
        thr = self.threshold_config.threshold
        return SwitchDecision(
            switch=self._ema > thr, error=e, error_ema=self._ema, output=self._ema - thr,
            speed=cmd_v, warming_up=False, locked=False, gated=False, kind="threshold",
            tick=self._ticks, warmup_ticks=self._warmup_n, threshold=thr)
