"""Control modes and what each allows (EMICS.md "Levels of autonomy, control modes").

Decisions (documented, configurable by building another :class:`ModePolicy`):

- ``stop`` is always allowed for the operator, in every mode, as a safety stop (also in
  ``ri``, where otherwise "the operator's LOA button does nothing"; in ``ri`` the way out of
  an operator stop is EMICS's toggle stop -> teleoperation, which fires by itself because a
  stopped robot with a goal has error 0.1, or the system);
- ``teleop``: operator may request teleoperation / stop; starts in teleoperation;
- ``autonomy``: operator may request autonomy / stop (otherwise only clicks goals); starts in
  autonomy;
- ``hi``, ``mi``: operator may request any LOA (also ``shared``, shared control); start in
  teleoperation;
- ``ri``: operator only stop; starts in teleoperation;
- the switcher (EMICS) may switch only in ``mi`` and ``ri``; it never chooses ``shared``
  (its toggle maps shared -> autonomy).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from ocu_server.switching.loa import Loa


class ControlMode(StrEnum):
    TELEOP = "teleop"
    AUTONOMY = "autonomy"
    HI = "hi"
    MI = "mi"
    RI = "ri"


class Initiator(StrEnum):
    """Who asked for an LOA change. ``system`` (trial logic) bypasses the mode policy."""

    OPERATOR = "operator"
    EMICS = "emics"
    SYSTEM = "system"


@dataclass(frozen=True)
class ModePolicy:
    """Which LOAs the operator may request, whether the switcher may switch, initial LOA."""

    mode: ControlMode
    operator_loas: frozenset[Loa]
    switcher_enabled: bool
    initial_loa: Loa


_ALL = frozenset(Loa)

POLICIES: dict[ControlMode, ModePolicy] = {
    ControlMode.TELEOP: ModePolicy(ControlMode.TELEOP,
                                   frozenset({Loa.TELEOPERATION, Loa.STOP}), False,
                                   Loa.TELEOPERATION),
    ControlMode.AUTONOMY: ModePolicy(ControlMode.AUTONOMY,
                                     frozenset({Loa.AUTONOMY, Loa.STOP}), False, Loa.AUTONOMY),
    ControlMode.HI: ModePolicy(ControlMode.HI, _ALL, False, Loa.TELEOPERATION),
    ControlMode.MI: ModePolicy(ControlMode.MI, _ALL, True, Loa.TELEOPERATION),
    ControlMode.RI: ModePolicy(ControlMode.RI, frozenset({Loa.STOP}), True, Loa.TELEOPERATION),
}


def policy_for(mode: ControlMode | str) -> ModePolicy:
    """The policy of a control mode (accepts the string value)."""
    return POLICIES[ControlMode(mode)]
