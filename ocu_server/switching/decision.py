"""The per-tick output of a switcher."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class SwitchDecision:
    """One switcher tick.

    ``error``: raw (clamped) error of this tick (m/s); ``error_ema``: filtered error E (m/s);
    ``speed``: commanded linear velocity (m/s) fed to the rules; ``output``: defuzzified
    ``change_LOA`` (fuzzy) or E - threshold (threshold switcher), NaN when no decision was
    evaluated; ``tick``: counted (non-gated) ticks since reset; ``warmup_tick``: position in
    the current warm-up (1-based, 0 outside it); ``lockout_ticks_left``: remaining lockout.

    Switcher plugins (``switching/switchers``) may also set: ``target`` — the LOA to switch to
    (None = the EMICS toggle); ``initiator`` — who the change is attributed to (None = the
    switcher; a negotiated change won by the operator's offer is the operator's); ``rule`` — the
    1-based rule a First-activation rule base triggered; ``explanation`` — the "why" text;
    ``extra`` — further inputs/state for the "why" panel and the log (e.g. ``availability_deg``,
    ``intent_max``, ``negotiation``).
    """

    switch: bool
    error: float
    error_ema: float
    output: float
    speed: float
    warming_up: bool
    locked: bool
    gated: bool
    kind: str = "emics"
    tick: int = 0
    warmup_tick: int = 0
    warmup_ticks: int = 0
    lockout_ticks_left: int = 0
    threshold: float | None = None
    memberships: dict[str, dict[str, float]] = field(default_factory=dict)
    rule_activations: list[tuple[str, float]] = field(default_factory=list)
    target: str | None = None
    initiator: str | None = None
    rule: int | None = None
    explanation: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def evaluated(self) -> bool:
        """True if a decision was actually computed this tick."""
        return not (self.warming_up or self.locked or self.gated)

    def _dominant(self, var: str) -> str | None:
        terms = self.memberships.get(var)
        if not terms:
            return None
        name, mu = max(terms.items(), key=lambda kv: kv[1])
        return name if mu > 0.0 else None

    def _motion(self) -> str:
        return {"forward": "moving forward", "zero": "standing still",
                "reverse": "reversing"}.get(self._dominant("speed") or "",
                                            f"at {self.speed:+.3f} m/s")

    def reason(self) -> str:
        """A human-readable explanation of this decision."""
        e = f"{self.error_ema:.3f} m/s"
        if self.gated:
            return "switcher frozen: the expert has no active goal"
        if self.locked:
            return f"lockout after a switch: {self.lockout_ticks_left} ticks left"
        if self.warming_up:
            return (f"warming up (tick {self.warmup_tick} of {self.warmup_ticks}): "
                    f"goal-directed motion error {e}")
        if self.explanation is not None:
            return self.explanation
        if self.kind == "threshold":
            rel = ">" if self.switch else "<="
            return f"filtered error {e} {rel} threshold {self.threshold or math.nan:.3f} m/s"
        level = self._dominant("error") or "small"
        if self.switch:
            return f"goal-directed motion error {e} is {level} while {self._motion()}"
        if level == "large" and self._dominant("speed") == "reverse":
            return (f"goal-directed motion error {e} is large but the operator is reversing: "
                    f"no change")
        return f"goal-directed motion error {e} is {level} while {self._motion()}: no change"
