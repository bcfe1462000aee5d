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
from ocu_server.operators.perception import PrivateMap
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
    # Bump recovery (stated assumption, as the human model's back-off in docs/operators.md): a
    # driver who sees the robot pressed against something backs off for a moment, then follows
    # the plan more closely (half the lookahead, 60 % speed) for a few seconds.
    backoff_speed: float = Field(0.1, gt=0.0, le=0.4, description="back-off speed after a "
                                                                  "bump, m/s")
    backoff_s: float = Field(1.0, gt=0.0, description="back-off duration, s")
    careful_s: float = Field(5.0, ge=0.0, description="careful driving after a bump, s")
    reclick_s: float = Field(2.0, gt=0.0, description="a goal not shown (lost click) or "
                             "aborted this long after the click is clicked again, s")
    stuck_s: float = Field(0.5, gt=0.0, description="commanded but not moving this long while "
                                                    "in contact = a bump, s")


class ScriptedDriver:
    """Teleoperates along the static-map plan to the next route waypoint."""

    name = "scripted"

    def __init__(self, arena: Arena, rng: np.random.Generator,
                 config: DriverConfig | None = None) -> None:
        self.arena = arena
        self.rng = rng
        self.cfg = config if config is not None else DriverConfig()
        self.planner = PathPlanner(arena.static_map)
        # what the driver learns by bumping into things the map does not show (see _recover)
        self.private = PrivateMap(arena.static_map, view_range_m=0.8, view_half_angle=math.pi,
                                  confirm_scans=1)
        self._seen: deque[TrialState] = deque()
        self._path: np.ndarray | None = None
        self._path_goal: Pose2D | None = None
        self._path_t = -1e9
        self._noise = 0.0
        self._goal_sent: Pose2D | None = None
        self._goal_sent_t = -1e9
        self.driving = True
        self._last_cmd = Twist2D(0.0, 0.0)
        self._pressed_since: float | None = None   # in contact, commanding, not moving
        self._backoff_until = -1e9
        self._backoff_dir = -1.0                   # -1: reverse; +1: forward (rear bump)
        self._careful_until = -1e9
        self.bumps = 0                             # recoveries started (for tests and stats)

    # -- perception with a reaction delay ----------------------------------------------------
    def _perceive(self, state: TrialState) -> TrialState:
        self._seen.append(state)
        while len(self._seen) > 1 and state.t - self._seen[1].t >= self.cfg.reaction_s - 1e-9:
            self._seen.popleft()
        return self._seen[0]

    def _recover(self, state: TrialState) -> Twist2D | None:
        """The back-off command while recovering from a bump, else None (see DriverConfig)."""
        cfg = self.cfg
        t = state.t
        if t < self._backoff_until:
            return Twist2D(self._backoff_dir * cfg.backoff_speed, 0.0)
        moving = abs(state.velocity.v) > 0.02 or abs(state.velocity.w) > 0.05
        commanding = abs(self._last_cmd.v) > 0.02 or abs(self._last_cmd.w) > 0.05
        if not (state.in_contact and commanding and not moving):
            self._pressed_since = None
            return None
        if self._pressed_since is None:
            self._pressed_since = t
        if t - self._pressed_since < cfg.stuck_s:
            return None
        # pressed against something: back away from the side that was pushing
        self._backoff_dir = -1.0 if self._last_cmd.v >= 0.0 else 1.0
        self._backoff_until = t + cfg.backoff_s
        self._careful_until = self._backoff_until + cfg.careful_s
        self._pressed_since = None
        self._path = None  # re-read the map from where the robot ends up
        self.bumps += 1
        # the camera shows what the robot ran into: remember it when the map does not show it
        if self.private.observe(state.scan, degraded=state.noise_active):
            self.planner = PathPlanner(self.private.map)
        return Twist2D(self._backoff_dir * cfg.backoff_speed, 0.0)

    def _steer(self, seen: TrialState, target: Pose2D, dt: float) -> Twist2D:
        cfg = self.cfg
        pose = seen.pose
        careful = seen.t < self._careful_until
        lookahead = cfg.lookahead_m * (0.5 if careful else 1.0)
        speed = cfg.speed * (0.6 if careful else 1.0)
        if (self._path is None or not same_goal(self._path_goal, target)
                or seen.t - self._path_t >= cfg.replan_s):
            self._path = self.planner.plan(pose.x, pose.y, target.x, target.y)
            self._path_goal, self._path_t = target, seen.t
        path = self._path
        if path is None or len(path) == 0:
            return Twist2D(0.0, 0.0)
        d = np.hypot(path[:, 0] - pose.x, path[:, 1] - pose.y)
        i0 = int(np.argmin(d))
        ahead = np.nonzero(d[i0:] >= lookahead)[0]
        px, py = path[i0 + int(ahead[0])] if len(ahead) else path[-1]
        alpha = wrap_angle(math.atan2(py - pose.y, px - pose.x) - pose.theta)
        dist_goal = math.hypot(target.x - pose.x, target.y - pose.y)
        # Ornstein-Uhlenbeck steering error: a human's hand is not perfectly steady.
        k = dt / cfg.noise_tau_s
        self._noise += -k * self._noise + cfg.steering_noise * math.sqrt(2 * k) * float(
            self.rng.standard_normal())
        if abs(alpha) > cfg.turn_in_place_rad:
            return Twist2D(0.0, math.copysign(cfg.max_w, alpha))
        v = speed * max(0.3, math.cos(alpha)) * min(1.0, 0.4 + dist_goal)
        w = 2.0 * v * math.sin(alpha) / max(lookahead, 1e-6) + self._noise
        return Twist2D(v, max(-cfg.max_w, min(cfg.max_w, w)))

    def drive(self, state: TrialState) -> tuple[Twist2D, Pose2D | None]:
        """(teleop command, goal to click or None) for this tick."""
        target = route_goal(self.arena, state)
        seen = self._perceive(state)
        goal = None
        if target is not None and not same_goal(target, self._goal_sent):
            goal = self._goal_sent = target
            self._goal_sent_t = state.t
        elif (target is not None and state.t - self._goal_sent_t >= self.cfg.reclick_s
              and (not same_goal(state.goal, target)
                   or state.goal_status in ("aborted", "cancelled"))):
            # the click was lost (weak comms) or the goal was given up: click it again
            goal = target
            self._goal_sent_t = state.t
        if target is None:
            self._last_cmd = Twist2D(0.0, 0.0)
            return self._last_cmd, goal
        dt = 1.0 / 20.0 if len(self._seen) < 2 else max(self._seen[-1].t - self._seen[-2].t, 1e-3)
        cmd = self._recover(state) if state.loa == "teleoperation" else None
        if cmd is None:
            cmd = self._steer(seen, target, dt)
        self._last_cmd = cmd
        return cmd, goal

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
