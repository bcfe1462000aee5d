"""The Trial's inputs, outputs and events: the one command interface shared by browsers (through the
server), simulated operators and headless runs.

Units: m, m/s, rad, rad/s, s (simulated time). Poses are in the world (map) frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.intent.availability import OperatorStateSample


@dataclass(frozen=True, slots=True)
class OperatorInput:
    """What the operator did since the previous tick. Everything is optional.

    ``teleop`` is a new joystick/keyboard command (held by the Trial until replaced or until the
    deadman timeout expires); ``goal`` a click-to-goal; ``loa`` an LOA button press;
    ``task_answer`` an answer to the current secondary-task prompt; ``pose_estimate`` an
    operator's "2D Pose Estimate" (re-initialise the localisation around that pose).
    """

    teleop: Twist2D | None = None
    goal: Pose2D | None = None
    cancel_goal: bool = False
    loa: str | None = None
    task_answer: dict[str, Any] | None = None
    operator_state: OperatorStateSample | None = None
    """Where the operator's attention is (browser focus/visibility/idle, or a simulated one)."""
    negotiation: str | None = None
    """An answer to the switcher's offer: ``accept`` or ``refuse`` (NEMICS)."""
    pose_estimate: Pose2D | None = None


NO_INPUT = OperatorInput()


@dataclass(frozen=True, slots=True)
class Event:
    """Something that matters to a study, at simulated time ``t`` (s).

    ``type`` is one of: ``loa_changed``, ``loa_refused``, ``goal_status``, ``collision``,
    ``noise``, ``region``, ``deadman``, ``comms``, ``task_prompt``, ``task_answer``,
    ``input_clamped``, ``trial_end``; switchers add ``operator_state`` (availability class or
    focus changed), ``intent`` (BOIR posterior, every ``intent.log_every`` updates and on an
    AIRM click) and ``negotiation`` (NEMICS: ``phase`` offer / offer_lost / started / agreed /
    cancelled).
    """

    t: float
    type: str
    data: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"t": self.t, "type": self.type, **self.data}


@dataclass(frozen=True, slots=True)
class ScanSnapshot:
    """The robot's own (possibly noisy) laser scan: ranges (m) at angles in the laser frame."""

    t: float
    angle_min: float
    angle_increment: float
    range_max: float
    ranges: npt.NDArray[np.float64]
    laser_pose: Pose2D  # world-frame pose of the laser at the time of the scan (true pose)


@dataclass(frozen=True, slots=True)
class TrialState:
    """A read-only snapshot of a Trial after a tick (what the OCU displays)."""

    tick: int
    t: float
    pose: Pose2D                      # true pose
    pose_estimate: Pose2D             # localisation estimate (what the robot believes)
    velocity: Twist2D                 # true velocity
    cmd: Twist2D                      # commanded velocity (LOA multiplexer output)
    expert_cmd: Twist2D | None        # the expert's suggestion, None without an active goal
    loa: str
    mode: str
    goal: Pose2D | None
    goal_status: str                  # idle | active | succeeded | aborted | cancelled
    path: npt.NDArray[np.float64] | None
    path_version: int
    scan: ScanSnapshot | None
    error: float                      # latest raw goal-directed motion error (m/s)
    error_ema: float                  # filtered error (m/s)
    switcher: dict[str, Any] | None   # last switcher decision (memberships, rule activations)
    collisions: int
    in_contact: bool
    active_regions: tuple[str, ...]
    noise_active: bool
    comms: dict[str, float] | None    # weak-comms parameters where the robot is, else None
    route_index: int                  # index of the next route waypoint
    completed: bool
    operator_state: dict[str, Any] | None = None  # cognitive availability (intent/availability)
    intent: dict[str, Any] | None = None          # BOIR posterior over candidate goals
    negotiation: dict[str, Any] | None = None     # the switcher's status (NEMICS tiles)
