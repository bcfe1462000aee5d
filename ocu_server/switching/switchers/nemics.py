"""``nemics``: negotiated LOA transfer (SMC 2022; FOLLOWUPS.md section 5).

EMICS no longer switches: when its fuzzy output says *change* it **offers** the other LOA (then
keeps its lockout and warm-up). The operator's LOA buttons (teleoperation / autonomy) become
offers too. A :class:`Negotiation` decides, one tick per switcher tick (0.2 s):

- DISABLED: clear the current suggestions h, a and the standing offers H, A; a utility delta
  arriving -> ENABLED (here a delta is available on every tick, so DISABLED lasts one tick after
  each agreement; suggestions made while disabled are lost, as in the code).
- ENABLED: h set and != current LOA -> ACTIVE, human-initiated (H = h); else a set and !=
  current -> ACTIVE, AI-initiated (A = a). The clock starts; the human has priority. (Our
  deviation: h == current LOA is cleared here, so a stale press of the current LOA cannot refuse
  a later AI offer in advance.)
- ACTIVE (t = time since the start, deadline T = 6 s): (1) t > T: agreed = H, else A, else the
  current LOA; (2) H set: agreed = h if h differs from H (the operator changed their offer) or
  h == a (the AI agrees); else the AI concedes when t > T |delta|^beta (beta = 0.2) -> agreed =
  H; (3) AI-initiated, no human offer yet: h == A -> agreed = A (accept); any other h -> H = h
  (a counter-offer, e.g. the current LOA = refuse) and rule 2 from the next tick.
- On agreement: the agreed LOA is applied (if it differs), DISABLED, the tile is green 3 s.

Net effect: an AI offer with no reply wins at the deadline; a standing human offer wins by the
deadline at the latest.

The utility delta (how it was produced is NOT FOUND): ``delta_source`` ``error`` (default, our
choice after the lab's commented-out attempt, commit 121d06b: u_current = 1 - 10 E, u_alt = 1,
delta = min(1, 10 E)) or ``fixed`` (``delta``).

**STOP (our choice, NOT FOUND in the code, where stop could not be reached):** the operator's
STOP never goes through the negotiation: it is applied at once by the LOA multiplexer (the robot
stops on that tick) and cancels any negotiation in progress (event ``negotiation`` with
``phase: cancelled``). Offers of stop are never made.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from pydantic import Field

from ocu_server.switching.config import EmicsConfig
from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.emics import Emics
from ocu_server.switching.loa import Loa
from ocu_server.switching.switchers.base import SwitcherInput

_EPS = 1e-9
NONE = -1


class NemicsConfig(EmicsConfig):
    """EMICS's filter and rule base plus the negotiation parameters."""

    deadline_s: float = Field(6.0, gt=0.0, description="negotiation deadline T (s)")
    beta: float = Field(0.2, gt=0.0, description="AI concession exponent")
    delta_source: Literal["error", "fixed"] = Field(
        "error", description="utility delta: min(1, 10 E) or the fixed 'delta'")
    delta: float = Field(0.5, ge=0.0, le=1.0, description="fixed utility delta |Delta|")
    agreed_display_s: float = Field(3.0, ge=0.0, description="agreed tile shown green (s)")


@dataclass
class Agreement:
    loa: int
    by: Literal["operator", "emics", "none"]
    reason: str
    t: float


class Negotiation:
    """The NEMICS state machine on integer LOA codes (1 teleoperation, 2 autonomy)."""

    def __init__(self, deadline_s: float = 6.0, beta: float = 0.2, dt: float = 0.2) -> None:
        self.deadline_s, self.beta, self.dt = deadline_s, beta, dt
        self.phase: Literal["disabled", "enabled", "active"] = "disabled"
        self.h = self.a = self.H = self.A = NONE
        self.human_initiated = False
        self._start_tick = 0
        self._tick = 0
        self.elapsed_s = 0.0
        self.delta = 0.0

    def suggest_human(self, loa: int) -> None:
        self.h = loa

    def suggest_ai(self, loa: int) -> None:
        self.a = loa

    def cancel(self) -> None:
        self.phase = "disabled"
        self.h = self.a = self.H = self.A = NONE

    @property
    def progress(self) -> float:
        """t/T while active (for the deadline bar), else -1."""
        return min(self.elapsed_s / self.deadline_s, 1.0) if self.phase == "active" else -1.0

    def concession_s(self, delta: float) -> float:
        """When the AI concedes to a standing human offer: T |delta|^beta (s)."""
        return float(self.deadline_s * abs(delta) ** self.beta)

    def tick(self, t: float, current: int, delta: float | None) -> Agreement | None:
        """One negotiation tick at sim time ``t`` (s); ``delta`` None = no utility message."""
        self._tick += 1
        if self.phase == "disabled":
            self.h = self.a = self.H = self.A = NONE
            if delta is not None:
                self.phase = "enabled"
                self.delta = delta
            return None
        if delta is not None:
            self.delta = delta
        if self.phase == "enabled":
            if self.h == current:
                # Pressing the current LOA outside a negotiation means nothing (our choice: in
                # the code it stayed as h and would refuse the next AI offer in advance).
                self.h = NONE
            if self.h > 0 and self.h != current:
                self.phase, self.human_initiated, self.H = "active", True, self.h
            elif self.a > 0 and self.a != current:
                self.phase, self.human_initiated, self.A = "active", False, self.a
            else:
                return None
            self._start_tick = self._tick
            self.elapsed_s = 0.0
            return None
        # active
        self.elapsed_s = (self._tick - self._start_tick) * self.dt
        el = self.elapsed_s
        result: Agreement | None = None
        if el > self.deadline_s + _EPS:
            if self.H > 0:
                result = Agreement(self.H, "operator", "deadline: the operator's offer", t)
            elif self.A > 0:
                result = Agreement(self.A, "emics", "deadline: the AI's offer wins", t)
            else:
                result = Agreement(current, "none", "deadline: no offer", t)
        elif self.H > 0:
            if self.h > 0 and self.h != self.H:
                result = Agreement(self.h, "operator", "the operator changed their offer", t)
            elif self.h > 0 and self.h == self.a:
                result = Agreement(self.h, "operator", "the AI agreed with the operator", t)
            elif el > self.concession_s(self.delta) + _EPS:
                result = Agreement(self.H, "operator",
                                   f"the AI conceded after {el:.1f} s (delta {self.delta:.2f})", t)
        elif self.h > 0:
            if self.h == self.A:
                result = Agreement(self.A, "emics", "the operator accepted the AI's offer", t)
            else:
                self.H = self.h
        if result is not None:
            self.phase = "disabled"
            self.h = self.a = self.H = self.A = NONE
        return result


def _loa_name(code: int) -> str | None:
    return Loa.from_code(code).value if code > 0 else None


class NemicsSwitcher(Emics):
    """EMICS that offers instead of switching, with the operator in the negotiation."""

    kind = "nemics"

    def __init__(self, config: NemicsConfig | None = None) -> None:
        self.nemics_config = cfg = config or NemicsConfig()
        self.negotiation = Negotiation(cfg.deadline_s, cfg.beta, cfg.dt)
        self._events: list[tuple[str, dict[str, Any]]] = []
        self._agreed: tuple[str, float] | None = None  # (loa, until t)
        self._last_t = 0.0
        self._pending_human: tuple[int, float] | None = None
        super().__init__(cfg)

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "negotiation"):
            self.negotiation.cancel()
            self._events = []
            self._agreed = None

    def _delta(self) -> float:
        cfg = self.nemics_config
        if cfg.delta_source == "fixed":
            return cfg.delta
        return min(1.0, 10.0 * self._ema)

    def operator_request(self, loa: Loa, t: float) -> bool:
        if loa not in (Loa.TELEOPERATION, Loa.AUTONOMY):
            return False
        neg = self.negotiation
        if neg.phase == "disabled":
            self._events.append(("negotiation", {"phase": "offer_lost", "by": "operator",
                                                 "loa": loa.value,
                                                 "reason": "negotiation disabled"}))
            return True
        neg.suggest_human(loa.code)
        self._events.append(("negotiation", {"phase": "offer", "by": "operator",
                                             "loa": loa.value}))
        return True

    def on_operator_stop(self, t: float) -> None:
        neg = self.negotiation
        if neg.phase == "active":
            self._events.append(("negotiation", {"phase": "cancelled", "reason": "operator STOP",
                                                 "human_offer": _loa_name(neg.H),
                                                 "ai_offer": _loa_name(neg.A)}))
        neg.cancel()

    def step(self, inp: SwitcherInput) -> SwitchDecision:
        self._last_t = inp.t
        d = self.update(inp.expert_v, inp.cmd_v, inp.goal_active)
        neg = self.negotiation
        cur = inp.loa.code
        if d.switch and inp.switcher_enabled:
            offer = inp.loa.toggled()
            if neg.phase == "disabled":
                self._events.append(("negotiation", {"phase": "offer_lost", "by": "emics",
                                                     "loa": offer.value,
                                                     "reason": "negotiation disabled"}))
            else:
                neg.suggest_ai(offer.code)
                self._events.append(("negotiation", {"phase": "offer", "by": "emics",
                                                     "loa": offer.value,
                                                     "reason": d.reason()}))
        was = neg.phase
        initiated_by_human = neg.human_initiated
        offer_code = neg.H if neg.human_initiated else neg.A
        agreement = neg.tick(inp.t, cur, self._delta())
        if was != "active" and neg.phase == "active":
            self._events.append(("negotiation", {
                "phase": "started", "initiator": "operator" if neg.human_initiated else "emics",
                "human_offer": _loa_name(neg.H), "ai_offer": _loa_name(neg.A),
                "deadline_s": neg.deadline_s, "delta": neg.delta,
                "concession_s": neg.concession_s(neg.delta)}))
        extra: dict[str, Any] = {"negotiation": self.status()}
        if agreement is None:
            reason = d.reason()
            if d.switch:
                reason = f"{reason}: offered {inp.loa.toggled().value}"
            return _replace(d, switch=False, explanation=reason, extra=extra)
        agreed = Loa.from_code(agreement.loa)
        self._agreed = (agreed.value, inp.t + self.nemics_config.agreed_display_s)
        self._events.append(("negotiation", {
            "phase": "agreed", "loa": agreed.value, "by": agreement.by,
            "reason": agreement.reason, "elapsed_s": round(neg.elapsed_s, 6),
            "initiator": "operator" if initiated_by_human else "emics",
            "outcome": _outcome(agreement, initiated_by_human, offer_code)}))
        extra = {"negotiation": self.status()}
        why = f"negotiated {agreed.value}: {agreement.reason}"
        if agreed is inp.loa:
            return _replace(d, switch=False, explanation=f"{why} (no change)", extra=extra)
        return _replace(d, switch=True, target=agreed.value,
                        initiator="emics" if agreement.by == "emics" else "operator",
                        explanation=why, extra=extra)

    def status(self) -> dict[str, Any]:
        neg = self.negotiation
        agreed = None
        if self._agreed is not None and self._last_t < self._agreed[1] - _EPS:
            agreed = self._agreed[0]
        return {"phase": neg.phase, "human_offer": _loa_name(neg.H),
                "ai_offer": _loa_name(neg.A),
                "progress": round(neg.progress, 4),
                "remaining_s": (round(max(neg.deadline_s - neg.elapsed_s, 0.0), 3)
                                if neg.phase == "active" else None),
                "deadline_s": neg.deadline_s, "agreed": agreed}

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        out, self._events = self._events, []
        return out


def _outcome(agreement: Agreement, human_initiated: bool, offer: int) -> str:
    """How a negotiation ended, from the initiator's point of view: ``timed_out`` (the
    deadline decided), ``accepted`` (the initiator's offer was agreed before it), ``refused``
    (an AI offer the operator countered), ``withdrawn`` (the operator changed their own offer)."""
    if agreement.reason.startswith("deadline"):
        return "timed_out"
    if agreement.loa == offer:
        return "accepted"
    return "withdrawn" if human_initiated else "refused"


def _replace(d: SwitchDecision, **changes: Any) -> SwitchDecision:
    from dataclasses import replace

    out: SwitchDecision = replace(d, kind="nemics", **changes)
    return out
