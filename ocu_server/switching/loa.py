"""Levels of autonomy and the LOA multiplexer (which command reaches the robot).

Zeroing (EMICS.md: "on every LOA change the commanded velocity is set to zero first"): after
any change :attr:`LoaMux.zero_pending` is True and the next :meth:`LoaMux.select` returns
zero (and clears it), so the robot receives one zero command on the tick of the change and a
stale command of the old LOA never leaks into the new one.

Stop latch (default): a STOP requested by a person (the operator, or the experimenter through
``person=True``) holds until a person chooses another LOA; while it holds the switcher may not
leave stop (:meth:`LoaMux.switcher_toggle` is refused). ``stop_latch=False`` restores the 2017
behaviour, where the EMICS toggle takes stop to teleoperation (``TrialConfig.stop_latch``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum
from typing import TYPE_CHECKING

from ocu_server.geometry import ZERO_TWIST, Twist2D

if TYPE_CHECKING:
    from ocu_server.switching.decision import SwitchDecision
    from ocu_server.switching.modes import ControlMode, Initiator, ModePolicy


class Loa(StrEnum):
    """Level of autonomy; string values, integer codes 0/1/2 (3 = shared) via :attr:`code`.

    ``shared`` (shared control, FOLLOWUPS.md section 6): the operator's speed and a turn rate
    blended with a VFH+ avoider on the robot's own laser; only the operator chooses it."""

    STOP = "stop"
    TELEOPERATION = "teleoperation"
    AUTONOMY = "autonomy"
    SHARED = "shared"

    @property
    def code(self) -> int:
        return _CODES[self]

    @classmethod
    def from_code(cls, code: int) -> Loa:
        for loa, c in _CODES.items():
            if c == code:
                return loa
        raise ValueError(f"unknown LOA code {code!r} (0 stop, 1 teleoperation, 2 autonomy, "
                         f"3 shared)")

    def toggled(self) -> Loa:
        """The EMICS toggle: teleoperation <-> autonomy, stop -> teleoperation, shared ->
        autonomy (the lab's mixer); a switcher never chooses shared control."""
        if self is Loa.SHARED:
            return Loa.AUTONOMY
        return Loa.AUTONOMY if self is Loa.TELEOPERATION else Loa.TELEOPERATION


_CODES: dict[Loa, int] = {Loa.STOP: 0, Loa.TELEOPERATION: 1, Loa.AUTONOMY: 2, Loa.SHARED: 3}


@dataclass(frozen=True)
class LoaChange:
    """An LOA change event. For EMICS changes the decision data is filled in."""

    initiator: Initiator
    previous: Loa
    new: Loa
    t: float
    reason: str
    error_ema: float | None = None
    speed: float | None = None
    rule_activations: list[tuple[str, float]] = field(default_factory=list)
    decision: SwitchDecision | None = None


@dataclass(frozen=True)
class Refusal:
    """A refused LOA request, with the reason (requests are never silently dropped)."""

    initiator: Initiator
    requested: Loa
    current: Loa
    t: float
    reason: str


class LoaMux:
    """Holds the current LOA under a control mode's policy and selects the robot command."""

    def __init__(self, mode: ControlMode | str, initial_loa: Loa | None = None,
                 policy: ModePolicy | None = None, stop_latch: bool = True) -> None:
        from ocu_server.switching.modes import policy_for

        self.policy = policy or policy_for(mode)
        self.mode = self.policy.mode
        self.loa: Loa = initial_loa if initial_loa is not None else self.policy.initial_loa
        self.zero_pending = False
        self.history: list[LoaChange] = []
        self.stop_latch = stop_latch
        self.stop_latched = False  # a person's STOP holds (only a person may leave it)
        self._before_stop: Loa | None = None  # the LOA a latched stop interrupted

    def request(self, loa: Loa | str, initiator: Initiator | str, t: float,
                decision: SwitchDecision | None = None,
                person: bool | None = None) -> LoaChange | Refusal:
        """Ask for ``loa`` at sim time ``t`` (s). Returns the change or a refusal.

        ``person`` says the request comes from a person (default: the operator does; pass
        True for the experimenter's ``system`` requests): only a person's STOP latches, and
        only a person may leave a latched stop. Leaving a latched stop, the operator may also
        resume the LOA the stop interrupted where the mode would not let them pick it (``ri``).
        """
        from ocu_server.switching.modes import Initiator

        loa = Loa(loa)
        who = Initiator(initiator)
        by_person = (who is Initiator.OPERATOR) if person is None else person
        if self.stop_latched and loa is not Loa.STOP and not by_person:
            return Refusal(who, loa, self.loa, t,
                           "stop was requested by a person and holds until a person "
                           "chooses another LOA")
        resume = self.stop_latched and loa is self._before_stop
        if who is Initiator.OPERATOR and loa not in self.policy.operator_loas and not resume:
            allowed = ", ".join(sorted(x.value for x in self.policy.operator_loas))
            return Refusal(who, loa, self.loa, t,
                           f"mode {self.mode.value}: the operator may not request {loa.value} "
                           f"(allowed: {allowed})")
        if who is Initiator.EMICS and not self.policy.switcher_enabled:
            return Refusal(who, loa, self.loa, t,
                           f"mode {self.mode.value}: the switcher may not change the LOA")
        if loa is self.loa:
            if loa is Loa.STOP and by_person and self.stop_latch and not self.stop_latched:
                self.stop_latched = True  # a person's STOP latches a stop the switcher made
                self._before_stop = None
            return Refusal(who, loa, self.loa, t, f"already in {loa.value}")
        reason = (decision.reason() if decision is not None
                  else f"{who.value} requested {loa.value}")
        change = LoaChange(
            who, self.loa, loa, t, reason,
            error_ema=decision.error_ema if decision is not None else None,
            speed=decision.speed if decision is not None else None,
            rule_activations=list(decision.rule_activations) if decision is not None else [],
            decision=decision)
        self.loa = loa
        self.zero_pending = True
        self.history.append(change)
        if loa is Loa.STOP and by_person and self.stop_latch:
            self.stop_latched = True
            self._before_stop = change.previous
        elif loa is not Loa.STOP:
            self.stop_latched = False
            self._before_stop = None
        return change

    def switcher_toggle(self, t: float, decision: SwitchDecision | None = None
                        ) -> LoaChange | Refusal:
        """Apply the EMICS toggle (teleoperation <-> autonomy, stop -> teleoperation;
        refused while a person's stop is latched)."""
        from ocu_server.switching.modes import Initiator

        return self.request(self.loa.toggled(), Initiator.EMICS, t, decision)

    def select(self, teleop_cmd: Twist2D, autonomy_cmd: Twist2D,
               shared_cmd: Twist2D | None = None) -> Twist2D:
        """The command actually sent to the robot: zero in stop and on the tick right after
        a change, else the command of the current LOA (``shared_cmd``: the blended shared-
        control command; zero in shared control when not given)."""
        if self.zero_pending:
            self.zero_pending = False
            return ZERO_TWIST
        if self.loa is Loa.TELEOPERATION:
            return teleop_cmd
        if self.loa is Loa.AUTONOMY:
            return autonomy_cmd
        if self.loa is Loa.SHARED and shared_cmd is not None:
            return shared_cmd
        return ZERO_TWIST
