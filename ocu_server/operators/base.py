"""The operator interface: what a browser, a script or a simulated operator does each tick.

An operator sees only what an OCU shows (the arena it was given at the start, each tick's
:class:`~ocu_server.trial.types.TrialState` and events) and answers with an
:class:`~ocu_server.trial.types.OperatorInput` — the same command interface the server uses.
"""

from __future__ import annotations

from typing import Protocol

from ocu_server.arena import Arena
from ocu_server.geometry import Pose2D
from ocu_server.trial.types import Event, OperatorInput, TrialState


class Operator(Protocol):
    """A (simulated) operator driving a Trial through the command interface."""

    name: str

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        """Decide this tick's input from the latest state and the previous tick's events."""
        ...


def route_goal(arena: Arena, state: TrialState) -> Pose2D | None:
    """The pose of the next route waypoint, or None once the route is done."""
    route = arena.scenario.route
    if state.route_index >= len(route):
        return None
    wp = arena.scenario.waypoints[route[state.route_index]]
    return Pose2D(wp.x, wp.y, wp.theta)


def same_goal(a: Pose2D | None, b: Pose2D | None, tol: float = 1e-6) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a.x - b.x) < tol and abs(a.y - b.y) < tol and abs(a.theta - b.theta) < tol
