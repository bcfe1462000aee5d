"""The error filter, warm-up, gating and lockout shared by both switchers.

Per ``update`` (one switcher tick, EMICS.md):

1. inputs must be finite (else ``ValueError``; nothing is changed);
2. raw error ``e = min(|expert_v - cmd_v|, error_clamp)`` (m/s);
3. lockout: for ``lockout_ticks`` ticks after a switch nothing is evaluated and samples are
   ignored (the original blocked its node). Lockout is *time*: it counts down on every tick,
   gated or not. When it ends the filter restarts with a fresh warm-up;
4. gating (``gate_on_goal``): with no active goal the tick is not counted and the state is kept;
5. warm-up: for the first ``N`` counted ticks ``E = (sum of samples so far) / N``, no decision;
6. afterwards ``E = a * e + (1 - a) * E`` and the subclass decides; a switch starts the lockout.

Operator switches do not touch any of this (:meth:`notify_operator_switch` is a no-op hook).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from ocu_server.switching.config import _FilterConfig
from ocu_server.switching.decision import SwitchDecision

if TYPE_CHECKING:
    from ocu_server.switching.loa import Loa
    from ocu_server.switching.switchers.base import SwitcherInput


class FilteredSwitcher:
    """Base class: subclasses implement :meth:`_decide`."""

    kind: str = "emics"

    def __init__(self, config: _FilterConfig) -> None:
        self.config = config
        self._alpha = config.effective_alpha
        self._one_minus_alpha = 1.0 - self._alpha
        self._warmup_n = config.effective_warmup_ticks
        self._lockout_n = config.lockout_ticks
        self.reset()

    # -- state ---------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget everything (filter, warm-up, lockout, tick counter)."""
        self._ema = 0.0
        self._warm_sum = 0.0
        self._warm_count = 0
        self._lockout_left = 0
        self._restart_after_lockout = False
        self._ticks = 0

    def _restart_filter(self) -> None:
        self._ema = 0.0
        self._warm_sum = 0.0
        self._warm_count = 0

    @property
    def error_ema(self) -> float:
        """Current filtered error E (m/s)."""
        return self._ema

    @property
    def locked(self) -> bool:
        return self._lockout_left > 0

    @property
    def ticks(self) -> int:
        """Counted (non-gated, non-locked) ticks since reset."""
        return self._ticks

    def notify_operator_switch(self) -> None:
        """Hook for an operator-initiated LOA change. Deliberately does nothing: per EMICS.md
        operator switches neither reset the filter nor start a lockout."""
        return None

    # -- the plugin protocol (switching/switchers/base.py) ----------------------------------
    @property
    def rate_hz(self) -> float:
        return self.config.rate_hz

    def step(self, inp: SwitcherInput) -> SwitchDecision:
        """One tick of the common switcher protocol (uses the inputs EMICS needs)."""
        return self.update(inp.expert_v, inp.cmd_v, inp.goal_active)

    def operator_request(self, loa: Loa, t: float) -> bool:
        """An operator's LOA request: False = not handled here (it goes to the mux)."""
        return False

    def on_operator_stop(self, t: float) -> None:
        """The operator pressed STOP (nothing to cancel here)."""
        return None

    def status(self) -> dict[str, Any] | None:
        """Extra state for the OCU (None: nothing beyond the decision)."""
        return None

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        """Switcher events since the last call (type, data)."""
        return []

    # -- tick ----------------------------------------------------------------------------
    def update(self, expert_v: float, cmd_v: float, goal_active: bool) -> SwitchDecision:
        """One switcher tick. ``expert_v``: the expert's linear velocity (m/s); ``cmd_v``:
        the linear velocity actually commanded to the robot (m/s); ``goal_active``: whether
        the expert has an active goal."""
        if not (math.isfinite(expert_v) and math.isfinite(cmd_v)):
            raise ValueError(f"non-finite switcher input: expert_v={expert_v!r}, "
                             f"cmd_v={cmd_v!r}")
        e = abs(expert_v - cmd_v)
        clamp = self.config.error_clamp
        if clamp is not None:
            e = min(e, clamp)
        gated = self.config.gate_on_goal and not goal_active
        if self._lockout_left > 0:
            self._lockout_left -= 1
            left = self._lockout_left
            if left == 0:
                self._restart_after_lockout = True
            return self._plain(e, cmd_v, locked=True, gated=gated, lockout_left=left)
        if gated:
            return self._plain(e, cmd_v, locked=False, gated=True)
        if self._restart_after_lockout:
            self._restart_after_lockout = False
            self._restart_filter()
        self._ticks += 1
        if self._warm_count < self._warmup_n:
            self._warm_sum += e
            self._warm_count += 1
            self._ema = self._warm_sum / self._warmup_n
            return self._plain(e, cmd_v, locked=False, gated=False, warmup=self._warm_count)
        self._ema = self._alpha * e + self._one_minus_alpha * self._ema
        decision = self._decide(e, cmd_v)
        if decision.switch:
            self._lockout_left = self._lockout_n
            if self._lockout_n == 0:
                self._restart_filter()
        return decision

    def _plain(self, e: float, cmd_v: float, *, locked: bool, gated: bool, warmup: int = 0,
               lockout_left: int = 0) -> SwitchDecision:
        return SwitchDecision(
            switch=False, error=e, error_ema=self._ema, output=math.nan, speed=cmd_v,
            warming_up=warmup > 0, locked=locked, gated=gated, kind=self.kind,
            tick=self._ticks, warmup_tick=warmup, warmup_ticks=self._warmup_n,
            lockout_ticks_left=lockout_left, threshold=self._threshold())

    def _threshold(self) -> float | None:
        return None

    def _decide(self, e: float, cmd_v: float) -> SwitchDecision:  # pragma: no cover
        raise NotImplementedError
