"""move_base-like navigation: global potential planner + DWA + (optional) local costmap/recovery.

The same class drives the robot's own autonomy (local costmap from its laser, recovery
behaviours) and the EMICS *expert* (perfect static map, true pose and velocity, no laser, no
recovery: it reports the DWA command every tick while a goal is active).

``planner_frequency`` (Hz): how often the global path is re-extracted from the current pose.
The cost-to-go field is computed once per goal (the global costmap is static), so re-extracting
is a cheap traceback. Default 1 Hz for the autonomy (keeps the path starting at the robot, like
a move_base configured with a planner frequency, at ~1 ms a second); the expert re-extracts every
tick (10 Hz) because it must judge the robot from wherever the operator has driven it — unless the
robot is still within ``replan_min_deviation`` (expert: 5 cm) of the current path, where a new
extraction would give the same path. With 0 the path is only re-planned when needed (no path
point in the local window, the path runs into a local-costmap obstacle, or after a recovery).
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.nav import planner_kernels
from ocu_server.nav.costmap import (
    INSCRIBED,
    LETHAL,
    CostmapConfig,
    LocalCostmap,
    StaticCostmap,
)
from ocu_server.nav.dwa import DwaConfig, DwaDebug, DwaPlanner
from ocu_server.nav.global_planner import GlobalPlanner, GlobalPlannerConfig

F64Array = npt.NDArray[np.float64]
Scan = tuple[npt.ArrayLike, npt.ArrayLike, Pose2D | tuple[float, ...]]
"""(ranges (m), beam angles (rad, laser frame), laser pose on the robot (x, y[, th]) or Pose2D)."""


class GoalStatus(StrEnum):
    IDLE = "idle"
    ACTIVE = "active"
    SUCCEEDED = "succeeded"
    ABORTED = "aborted"
    CANCELLED = "cancelled"


class NavigatorConfig(BaseModel):
    """move_base parameters (defaults: the robot's autonomy)."""

    model_config = ConfigDict(extra="forbid")

    dwa: DwaConfig = Field(default_factory=DwaConfig)
    costmap: CostmapConfig = Field(default_factory=CostmapConfig)
    planner: GlobalPlannerConfig = Field(default_factory=GlobalPlannerConfig)
    use_local_costmap: bool = True
    recovery: bool = True
    planner_frequency: float = Field(1.0, ge=0.0, le=100.0, description="Hz; 0 = when needed")
    controller_patience: float = Field(
        5.0, ge=0.0, description="s without a valid command before recovery")
    oscillation_timeout: float = Field(
        20.0, ge=0.0, description="s without moving oscillation_distance before recovery; 0 = off")
    oscillation_distance: float = Field(0.5, ge=0.0, description="m")
    max_recoveries: int = Field(4, ge=0, le=20, description="recoveries before aborting")
    conservative_reset_dist: float = Field(
        1.5, ge=0.0, description="m; the first clearing keeps obstacles inside this square")
    recovery_rotation_speed: float = Field(0.8, gt=0.0, le=5.0, description="rad/s")
    planner_patience: float = Field(
        5.0, ge=0.0, description="s the autonomy keeps trying to re-plan before recovery")
    replan_min_deviation: float = Field(
        0.0, ge=0.0, le=1.0, description="m; a due re-extraction is skipped while the robot is "
        "within this distance of the current path (0 = always re-extract)")
    replan_around_obstacles: bool = Field(
        True, description="when the path runs into a local-costmap obstacle, re-plan on the "
        "static map combined with the local window (needs use_local_costmap)")
    blocked_replan_interval: float = Field(
        1.0, ge=0.0, description="s between two such obstacle re-plans (each ~10-25 ms)")


def expert_config() -> NavigatorConfig:
    """The EMICS expert: static costmap only, no recovery, path re-extracted every tick."""
    return NavigatorConfig(use_local_costmap=False, recovery=False, planner_frequency=10.0,
                           replan_min_deviation=0.05)


def autonomy_config() -> NavigatorConfig:
    """The robot's own navigation: local costmap from its laser, move_base-like recovery."""
    return NavigatorConfig(use_local_costmap=True, recovery=True, planner_frequency=1.0)


class Navigator:
    """Goal-directed navigation on a static map (world frame, m/rad, s)."""

    def __init__(self, static_map: OccupancyMap, config: NavigatorConfig | None = None) -> None:
        self.config = config or NavigatorConfig()
        cfg = self.config
        self.static_costmap = StaticCostmap.from_map(static_map, cfg.costmap)
        self.planner = GlobalPlanner(self.static_costmap, cfg.planner)
        self.dwa = DwaPlanner(cfg.dwa)
        self.dwa.inflation_radius = cfg.costmap.inflation_radius
        self.dwa.cost_scaling_factor = cfg.costmap.cost_scaling_factor
        self.local: LocalCostmap | None = (
            LocalCostmap(cfg.costmap, self.static_costmap) if cfg.use_local_costmap else None)
        self.status = GoalStatus.IDLE
        self.status_reason = ""
        self.goal: Pose2D | None = None
        self.path: F64Array | None = None
        self.path_version = 0
        self.last_debug: DwaDebug = DwaDebug()
        self.last_command = Twist2D()
        self.recoveries = 0
        self.recovery_state = "none"
        """none | clearing | rotating (the current recovery behaviour)."""
        self._pose: Pose2D | None = None
        self._last_plan_t = -math.inf
        self._last_valid_t = 0.0
        self._progress_t = 0.0
        self._progress_xy = (0.0, 0.0)
        self._plan_fail_t: float | None = None
        self._rot_left = 0.0
        self._rot_prev = 0.0
        self._t: float | None = None
        self._blocked_t = -math.inf
        self._validated = False

    # -- goal management ----------------------------------------------------------------
    def set_goal(self, goal: Pose2D, pose: Pose2D | None = None) -> GoalStatus:
        """Start navigating to ``goal``; aborted at once (with :attr:`status_reason`) if the
        goal is off the map, in an obstacle, or unreachable from ``pose`` (or the last pose
        seen by :meth:`update`)."""
        self.goal = goal
        self.dwa.reset()
        self.recoveries = 0
        self.recovery_state = "none"
        self._last_plan_t = -math.inf
        self._plan_fail_t = None
        self._blocked_t = -math.inf
        self._t = None
        self.planner.overlay(None, recompute=False)
        if pose is not None:
            self._pose = pose
        if not self.planner.set_goal(goal.x, goal.y):
            return self._finish(GoalStatus.ABORTED, self.planner.reason)
        self.status, self.status_reason = GoalStatus.ACTIVE, ""
        self._validated = self._pose is not None
        if self._pose is not None:
            path = self.planner.plan(self._pose.x, self._pose.y)
            if path is None:
                return self._finish(GoalStatus.ABORTED, self.planner.reason)
            self._set_path(path)
        else:
            self._set_path(None)
        return self.status

    def cancel(self) -> None:
        """Stop navigating (status ``cancelled`` if a goal was active)."""
        if self.status == GoalStatus.ACTIVE:
            self._finish(GoalStatus.CANCELLED, "cancelled")

    def _finish(self, status: GoalStatus, reason: str) -> GoalStatus:
        """End the goal: no path, zero command."""
        self.status, self.status_reason = status, reason
        self.recovery_state = "none"
        self.last_command = Twist2D()
        self._set_path(None)
        return status

    def _set_path(self, path: F64Array | None) -> None:
        same = (path is None and self.path is None) or (
            path is not None and self.path is not None and path.shape == self.path.shape
            and bool(np.allclose(path, self.path)))
        self.path = path
        if not same:
            self.path_version += 1

    @property
    def active(self) -> bool:
        return self.status == GoalStatus.ACTIVE

    # -- control ------------------------------------------------------------------------
    def update(self, t: float, pose: Pose2D, v: float, w: float, scan: Scan | None = None
               ) -> Twist2D:
        """One control tick at time ``t`` (s): pose (world), current velocity (m/s, rad/s) and
        an optional laser scan. Returns the velocity command (zero unless a goal is active)."""
        cfg = self.config
        self._pose = pose
        if self.local is not None:
            if scan is not None:
                ranges, angles, off = scan
                offset = off if isinstance(off, Pose2D) else Pose2D(*off)
                self.local.update(pose, ranges, angles, offset)
            else:  # no scan this tick: roll the window (static layer + remembered obstacles)
                self.local.update(pose, np.empty(0), np.empty(0))
        if self.status != GoalStatus.ACTIVE or self.goal is None:
            self.last_command = Twist2D()
            return self.last_command
        period = 1.0 / cfg.dwa.controller_frequency
        if self._t is None or t - self._t > 2.5 * period:
            # First tick of this goal, or resuming after a pause (e.g. the operator drove in
            # teleoperation): restart the patience clocks and re-plan from where the robot is.
            if self._t is not None:
                self._last_plan_t = -math.inf
                self.recovery_state = "none"
            self._last_valid_t = t
            self._progress_t, self._progress_xy = t, (pose.x, pose.y)
        self._t = t

        if self.recovery_state == "rotating":
            return self._rotate_recovery(t, pose, v, w)

        due = cfg.planner_frequency > 0.0 and t - self._last_plan_t >= 1.0 / cfg.planner_frequency \
            - 1e-9
        if self.path is None or (due and self._deviated(pose)):
            self._replan(t, pose)
            if self.path is None and not self._validated:
                # set_goal had no pose to check reachability with: abort now, as it would have
                self._finish(GoalStatus.ABORTED, self.planner.reason)
                return self.last_command
        elif due:
            self._last_plan_t = t
        elif self._path_blocked(t, pose):
            self._replan(t, pose, around_obstacles=True)
        if self.status != GoalStatus.ACTIVE:
            return self.last_command
        if self.path is None:
            return self._stall(t, pose, "no global path: " + self.planner.reason)

        costmap = self.local.costmap if self.local is not None else self.static_costmap
        cmd, valid, dbg = self.dwa.compute(pose, v, w, self.path, costmap, self.goal.theta)
        if dbg.state == "no_path" and valid is False:
            # The path left the local window (the robot was driven away): re-plan at once.
            self._replan(t, pose)
            if self.path is not None:
                cmd, valid, dbg = self.dwa.compute(pose, v, w, self.path, costmap,
                                                   self.goal.theta)
        self.last_debug = dbg
        if dbg.state == "reached":
            self._finish(GoalStatus.SUCCEEDED, "goal reached")
            return self.last_command
        if valid:
            self._last_valid_t = t
        if math.hypot(pose.x - self._progress_xy[0], pose.y - self._progress_xy[1]) \
                >= cfg.oscillation_distance:
            self._progress_t, self._progress_xy = t, (pose.x, pose.y)
        if cfg.recovery:
            if not valid and t - self._last_valid_t >= cfg.controller_patience:
                return self._start_recovery(t, pose, "no valid trajectory")
            if cfg.oscillation_timeout > 0.0 and dbg.state not in (
                    "rotating_to_goal", "stopping") \
                    and t - self._progress_t >= cfg.oscillation_timeout:
                return self._start_recovery(t, pose, "no progress")
        self.last_command = cmd if valid else Twist2D()
        return self.last_command

    def _deviated(self, pose: Pose2D) -> bool:
        """Whether the robot is farther than ``replan_min_deviation`` from the current path
        (a re-extraction from closer would return the same path)."""
        dev = self.config.replan_min_deviation
        if dev <= 0.0 or self.path is None:
            return True
        if self.path.shape[0] == 0 or self.path.dtype != np.float64:
            d2 = (self.path[:, 0] - pose.x) ** 2 + (self.path[:, 1] - pose.y) ** 2
            return bool(d2.min() > dev * dev)
        # compiled: the same squared distances and NaN rule as the numpy form above
        return bool(planner_kernels.min_sq_distance_above(np.ascontiguousarray(self.path), pose.x,
                                                          pose.y, dev * dev))

    def _path_blocked(self, t: float, pose: Pose2D) -> bool:
        """Whether the path runs into an inscribed/lethal local-costmap cell (beyond the
        robot's own footprint), and an obstacle re-plan is allowed now."""
        cfg = self.config
        if (self.local is None or not cfg.replan_around_obstacles or self.path is None
                or t - self._blocked_t < cfg.blocked_replan_interval - 1e-9):
            return False
        cm = self.local.costmap
        if self.path.dtype != np.float64 or cm.data.dtype != np.uint8:
            return self._path_blocked_numpy(pose)
        dwa = self.dwa.config
        # compiled (the same local path, distances and cell look-ups as the numpy form)
        return bool(planner_kernels.local_path_blocked(
            np.ascontiguousarray(self.path), pose.x, pose.y, dwa.prune_distance ** 2,
            (dwa.window_size / 2.0) ** 2, self.dwa.r_circ, np.ascontiguousarray(cm.data),
            cm.origin_x, cm.origin_y, cm.resolution))

    def _path_blocked_numpy(self, pose: Pose2D) -> bool:
        """The numpy reference of :meth:`_path_blocked`'s test (without its rate limit)."""
        assert self.local is not None and self.path is not None
        pts = self.dwa.local_path(pose, self.path)
        d = np.hypot(pts[:, 0] - pose.x, pts[:, 1] - pose.y)
        pts = pts[d > self.dwa.r_circ]
        if pts.shape[0] == 0:
            return False
        c = self.local.costmap.cost_at(pts[:, 0], pts[:, 1])  # 255 = beyond the window
        return bool(np.any((c == INSCRIBED) | (c == LETHAL)))

    def _replan(self, t: float, pose: Pose2D, around_obstacles: bool = False) -> None:
        self._last_plan_t = t
        if around_obstacles and self.local is not None:
            self._blocked_t = t
            self.planner.overlay(self.local.costmap)
            path = self.planner.plan(pose.x, pose.y)
            if path is None:  # blocked for good as far as the window shows: keep the map's
                self.planner.overlay(None)
            else:
                self._plan_fail_t = None
                self._set_path(path)
                return
        path = self.planner.plan(pose.x, pose.y)
        if path is not None:
            self._plan_fail_t = None
            self._validated = True
            self._set_path(path)
            return
        self._set_path(None)
        if self._plan_fail_t is None:
            self._plan_fail_t = t

    def _stall(self, t: float, pose: Pose2D, reason: str) -> Twist2D:
        """No global path: the expert reports zero; the autonomy recovers, then aborts."""
        self.last_debug = DwaDebug(state="no_path", reason=reason)
        self.last_command = Twist2D()
        if self.config.recovery and self._plan_fail_t is not None \
                and t - self._plan_fail_t >= self.config.planner_patience:
            self._plan_fail_t = t
            return self._start_recovery(t, pose, reason)
        return self.last_command

    # -- recovery (move_base: conservative reset, rotate, aggressive reset, rotate) -------
    def _start_recovery(self, t: float, pose: Pose2D, reason: str) -> Twist2D:
        cfg = self.config
        if self.recoveries >= cfg.max_recoveries:
            self._finish(GoalStatus.ABORTED, f"{reason}; gave up after {self.recoveries} "
                         "recoveries")
            return self.last_command
        step = self.recoveries % 4
        self.recoveries += 1
        self._last_valid_t = t
        self._progress_t, self._progress_xy = t, (pose.x, pose.y)
        self._last_plan_t = -math.inf  # re-plan after any recovery
        self.dwa.reset_escape()
        self.last_command = Twist2D()
        if step in (0, 2):
            self.recovery_state = "clearing"
            if self.local is not None:
                self.local.clear(cfg.conservative_reset_dist if step == 0 else None)
            self.recovery_state = "none"
            return self.last_command
        self.recovery_state = "rotating"
        self._rot_left, self._rot_prev = 2.0 * math.pi, pose.theta
        return self.last_command

    def _rotate_recovery(self, t: float, pose: Pose2D, v: float, w: float) -> Twist2D:
        cfg = self.config
        self._rot_left -= abs(wrap_angle(pose.theta - self._rot_prev))
        self._rot_prev = pose.theta
        speed = cfg.recovery_rotation_speed
        costmap = self.local.costmap if self.local is not None else self.static_costmap
        path = self.path if self.path is not None else np.array([[pose.x, pose.y]])
        if self._rot_left <= 0.0 or not self.dwa.check(pose, 0.0, speed, path, costmap):
            self.recovery_state = "none"
            self._last_valid_t = t
            self.last_command = Twist2D()
            return self.last_command
        self.last_debug = DwaDebug(state="recovery_rotate")
        self.last_command = Twist2D(0.0, speed)
        return self.last_command
