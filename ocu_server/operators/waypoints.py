"""Goal-clicking operators: ``waypoints`` (clicks each route waypoint and hands control to the
robot's autonomy) and ``idle`` (clicks the route goals but never drives nor switches LOA)."""

from __future__ import annotations

from ocu_server.arena import Arena
from ocu_server.geometry import Pose2D
from ocu_server.operators.base import route_goal, same_goal
from ocu_server.trial.types import NO_INPUT, Event, OperatorInput, TrialState

_RETRY_AFTER_S = 2.0
_MAX_RETRIES = 5


class WaypointsOperator:
    """Clicks the next route waypoint as goal whenever the last is reached.

    With ``request_autonomy`` it also asks for the autonomy LOA (where the mode lets it) so that
    the robot's planner drives; an aborted goal is clicked again after 2 s, at most 5 times.
    """

    name = "waypoints"

    def __init__(self, arena: Arena, request_autonomy: bool = True) -> None:
        self.arena = arena
        self.request_autonomy = request_autonomy
        self._sent: Pose2D | None = None
        self._sent_t = -1e9
        self._retries = 0
        self._loa_asked_t = -1e9
        self._loa_refused = False

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        for ev in events:
            if ev.type == "loa_refused" and ev.data.get("initiator") == "operator":
                self._loa_refused = True
        target = route_goal(self.arena, state)
        if target is None:
            return NO_INPUT
        goal: Pose2D | None = None
        if not same_goal(target, self._sent):
            goal, self._retries = target, 0
        elif (state.goal_status in ("aborted", "cancelled", "succeeded")
              and state.t - self._sent_t >= _RETRY_AFTER_S and self._retries < _MAX_RETRIES):
            goal = target
            self._retries += 1
        loa: str | None = None
        if (self.request_autonomy and not self._loa_refused and state.loa != "autonomy"
                and state.t - self._loa_asked_t >= _RETRY_AFTER_S):
            loa = "autonomy"
            self._loa_asked_t = state.t
        if goal is not None:
            self._sent, self._sent_t = goal, state.t
        if goal is None and loa is None:
            return NO_INPUT
        return OperatorInput(goal=goal, loa=loa)


class IdleOperator(WaypointsOperator):
    """Sets the route goals but never drives and never touches the LOA."""

    name = "idle"

    def __init__(self, arena: Arena) -> None:
        super().__init__(arena, request_autonomy=False)
