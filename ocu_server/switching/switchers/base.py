"""The one switcher protocol: every switcher plugin implements :class:`Switcher`.

Per tick (the switcher's own rate, 5 Hz by default) the Trial passes one :class:`SwitcherInput`
and gets one :class:`~ocu_server.switching.decision.SwitchDecision`: ``switch`` (apply now),
``target`` (None = the EMICS toggle), ``initiator`` (None = the switcher), the explanation for
the "why" panel and the log. Switchers that negotiate (NEMICS) also take the operator's LOA
requests (:meth:`Switcher.operator_request`), are told about STOP, expose a status for the OCU
and emit events. The Trial and the UI never branch on a switcher's name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.loa import Loa


@dataclass(frozen=True, slots=True)
class SwitcherInput:
    """One switcher tick's inputs (sim time ``t``, s).

    ``expert_v``: the expert's linear velocity (m/s; 0 without a goal); ``cmd_v``: the linear
    velocity commanded to the robot (m/s); ``goal_active``: the expert has an active goal;
    ``loa``: the current LOA; ``availability_deg``: the smoothed cognitive availability (deg,
    0 = attending the OCU; see ``intent/availability.py``); ``intent_max``: the smoothed maximum
    intent posterior m (0 before the first published value; see ``intent/boir.py``);
    ``switcher_enabled``: the control mode lets the switcher change the LOA (mi, ri).
    """

    t: float
    expert_v: float
    cmd_v: float
    goal_active: bool
    loa: Loa
    availability_deg: float = 0.0
    intent_max: float = 0.0
    switcher_enabled: bool = True


@runtime_checkable
class Switcher(Protocol):
    """A switcher plugin (see the module docstring)."""

    kind: str

    @property
    def rate_hz(self) -> float:
        """Tick rate (Hz); must divide the simulation rate."""
        ...

    @property
    def error_ema(self) -> float:
        """Filtered goal-directed motion error E (m/s), for the OCU."""
        ...

    def reset(self) -> None: ...

    def step(self, inp: SwitcherInput) -> SwitchDecision: ...

    def notify_operator_switch(self) -> None: ...

    def operator_request(self, loa: Loa, t: float) -> bool:
        """An operator's LOA request at ``t``: True = handled by the switcher (e.g. it becomes
        an offer in a negotiation), False = it goes straight to the LOA multiplexer."""
        ...

    def on_operator_stop(self, t: float) -> None:
        """The operator's STOP was applied (always immediate); cancel anything pending."""
        ...

    def status(self) -> dict[str, Any] | None:
        """Extra state for the OCU (e.g. the negotiation tiles), or None."""
        ...

    def take_events(self) -> list[tuple[str, dict[str, Any]]]:
        """Events (type, data) since the last call, for the trial log."""
        ...
