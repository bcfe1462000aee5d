"""Scripted teleoperation: a human-like driver that follows the static-map plan to each route
waypoint with pure pursuit, a reaction delay and steering noise; and the ``delegating`` HI
operator built on it.

The driver sees what an operator sees: the robot in the camera (its true pose, delayed by the
reaction time) and the static map. It also clicks each waypoint as the goal, as the
experimenter's route gives it, so the expert always knows where the robot should go.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.arena import Arena
from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.nav.planning import PathPlanner
from ocu_server.operators.base import route_goal, same_goal
from ocu_server.trial.types import Event, OperatorInput, TrialState


class DriverConfig(BaseModel):
    """How the scripted driver drives (m, m/s, rad/s, s)."""

    model_config = ConfigDict(extra="forbid")

    speed: float = Field(0.32, gt=0.0, le=0.4, description="preferred cruise speed, m/s")
    lookahead_m: float = Field(0.6, gt=0.05, description="pure-pursuit lookahead distance, m")
    turn_in_place_rad: float = Field(1.0, gt=0.0, description="heading error that makes the "
                                                              "driver stop and turn, rad")
    max_w: float = Field(0.8, gt=0.0, description="largest turn rate the driver uses, rad/s")
    reaction_s: float = Field(0.3, ge=0.0, description="delay between seeing and acting, s")
    steering_noise: float = Field(0.08, ge=0.0, description="std of the steering error, rad/s")
    noise_tau_s: float = Field(1.0, gt=0.0, description="correlation time of steering error, s")
    replan_s: float = Field(1.0, gt=0.0, description="how often the driver re-reads the map, s")


class ScriptedDriver:
    """Teleoperates along the static-map plan to the next route waypoint."""

    name = "scripted"

    def __init__(self, arena: Arena, rng: np.random.Generator,
                 config: DriverConfig | None = None) -> None:
        self.arena = arena
        self.rng = rng
        self.cfg = config if config is not None else DriverConfig()
        self.planner = PathPlanner(arena.static_map)
        self._seen: deque[TrialState] = deque()
        self._path: np.ndarray | None = None
        self._path_goal: Pose2D | None = None
        self._path_t = -1e9
        self._noise = 0.0
        self._goal_sent: Pose2D | None = None
        self.driving = True

    # -- perception with a reaction delay ----------------------------------------------------
    def _perceive(self, state: TrialState) -> TrialState:
        self._seen.append(state)
        while len(self._seen) > 1 and state.t - self._seen[1].t >= self.cfg.reaction_s - 1e-9:
            self._seen.popleft()
        return self._seen[0]

    def _steer(self, seen: TrialState, target: Pose2D, dt: float) -> Twist2D:
        cfg = self.cfg
        pose = seen.pose
        if (self._path is None or not same_goal(self._path_goal, target)
                or seen.t - self._path_t >= cfg.replan_s):
            self._path = self.planner.plan(pose.x, pose.y, target.x, target.y)
            self._path_goal, self._path_t = target, seen.t
        path = self._path
        if path is None or len(path) == 0:
            return Twist2D(0.0, 0.0)
        d = np.hypot(path[:, 0] - pose.x, path[:, 1] - pose.y)
        i0 = int(np.argmin(d))
        ahead = np.nonzero(d[i0:] >= cfg.lookahead_m)[0]
        px, py = path[i0 + int(ahead[0])] if len(ahead) else path[-1]
        alpha = wrap_angle(math.atan2(py - pose.y, px - pose.x) - pose.theta)
        dist_goal = math.hypot(target.x - pose.x, target.y - pose.y)
        # Ornstein-Uhlenbeck steering error: a human's hand is not perfectly steady.
        k = dt / cfg.noise_tau_s
        self._noise += -k * self._noise + cfg.steering_noise * math.sqrt(2 * k) * float(
            self.rng.standard_normal())
        if abs(alpha) > cfg.turn_in_place_rad:
            return Twist2D(0.0, math.copysign(cfg.max_w, alpha))
        v = cfg.speed * max(0.3, math.cos(alpha)) * min(1.0, 0.4 + dist_goal)
        w = 2.0 * v * math.sin(alpha) / max(cfg.lookahead_m, 1e-6) + self._noise
        return Twist2D(v, max(-cfg.max_w, min(cfg.max_w, w)))

    def drive(self, state: TrialState) -> tuple[Twist2D, Pose2D | None]:
        """(teleop command, goal to click or None) for this tick."""
        target = route_goal(self.arena, state)
        seen = self._perceive(state)
        goal = None
        if target is not None and not same_goal(target, self._goal_sent):
            goal = self._goal_sent = target
        if target is None:
            return Twist2D(0.0, 0.0), goal
        dt = 1.0 / 20.0 if len(self._seen) < 2 else max(self._seen[-1].t - self._seen[-2].t, 1e-3)
        return self._steer(seen, target, dt), goal

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        cmd, goal = self.drive(state)
        answer = _answer_tasks(events, state)
        return OperatorInput(teleop=cmd if self.driving else None, goal=goal, task_answer=answer)


def _answer_tasks(events: list[Event], state: TrialState) -> dict[str, object] | None:
    for ev in events:
        if ev.type == "task_prompt":
            return {"id": ev.data["id"], "answer": "same"}
    return None


class DelegatingOperator:
    """A scripted Human-Initiative operator.

    Drives by teleoperation; hands over to autonomy when a secondary task starts, works on the
    task for ``task_time_s`` (drawn per task: 34 s +- 6 s), answers it and takes back
    teleoperation; while the robot drives itself and seems stuck (slower than 0.05 m/s for
    ``stall_s``, e.g. confused by laser noise) or its goal is aborted, takes over.
    """

    name = "delegating"

    def __init__(self, arena: Arena, rng: np.random.Generator,
                 config: DriverConfig | None = None, task_time_s: float = 34.0,
                 task_time_sd_s: float = 6.0, stall_s: float = 4.0) -> None:
        self.driver = ScriptedDriver(arena, rng, config)
        self.rng = rng
        self.task_time_s, self.task_time_sd_s, self.stall_s = task_time_s, task_time_sd_s, stall_s
        self._task: tuple[str, float] | None = None  # (task id, time it will be answered)
        self._slow_since: float | None = None
        self._want: str | None = None

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        loa: str | None = None
        answer: dict[str, object] | None = None
        for ev in events:
            if ev.type == "task_prompt" and self._task is None:
                dur = max(5.0, self.task_time_s + self.task_time_sd_s * float(
                    self.rng.standard_normal()))
                self._task = (str(ev.data["id"]), state.t + dur)
                self._want = "autonomy"
        if self._task is not None and state.t >= self._task[1]:
            answer = {"id": self._task[0], "answer": "same"}
            self._task = None
            self._want = "teleoperation"
        if self._task is None and state.loa == "autonomy":
            if state.goal_status == "aborted":
                self._want = "teleoperation"
            if abs(state.velocity.v) < 0.05 and state.goal_status == "active":
                self._slow_since = state.t if self._slow_since is None else self._slow_since
                if state.t - self._slow_since >= self.stall_s:
                    self._want = "teleoperation"
            else:
                self._slow_since = None
        if self._want is not None and self._want != state.loa:
            loa = self._want
        if self._want == state.loa:
            self._want = None
        cmd, goal = self.driver.drive(state)
        teleop = cmd if state.loa == "teleoperation" and self._task is None else None
        if state.loa == "teleoperation" and self._task is not None:
            teleop = Twist2D(0.0, 0.0)  # busy with the task: hands off the stick
        if (goal is None and state.goal_status in ("aborted", "cancelled")
                and loa == "teleoperation"):
            goal = route_goal(self.driver.arena, state)
        return OperatorInput(teleop=teleop, goal=goal, loa=loa, task_answer=answer)
