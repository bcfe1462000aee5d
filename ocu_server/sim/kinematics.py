"""Differential-drive kinematics with acceleration limits (world frame, m, rad, s).

Integration scheme: within one step the velocities follow the acceleration-limited ramp
(linear in time up to the target, then constant), and the pose is integrated with the
*average* linear and angular velocity over the step along an exact constant-curvature arc.
For a step with constant velocity (no ramp) this is exact; during a ramp the travelled
distance and turned angle are exact (the averages are exact integrals of piecewise-linear
profiles), only the path shape within the step is approximated by one arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.sim.limits import RobotLimits


@dataclass(frozen=True, slots=True)
class RobotState:
    """True robot state: pose (world frame) and body velocities v (m/s), w (rad/s)."""

    pose: Pose2D
    v: float = 0.0
    w: float = 0.0


def integrate_arc(pose: Pose2D, v: float, w: float, dt: float) -> Pose2D:
    """Exact pose after moving with constant (v, w) for dt seconds (unicycle arc)."""
    dth = w * dt
    if abs(dth) < 1e-9:
        # second-order expansion of the arc for tiny rotations (avoids 0/0)
        mid = pose.theta + 0.5 * dth
        d = v * dt
        return Pose2D(pose.x + d * math.cos(mid), pose.y + d * math.sin(mid),
                      wrap_angle(pose.theta + dth))
    r = v / w
    th1 = pose.theta + dth
    return Pose2D(pose.x + r * (math.sin(th1) - math.sin(pose.theta)),
                  pose.y - r * (math.cos(th1) - math.cos(pose.theta)),
                  wrap_angle(th1))


def _ramp(v0: float, target: float, acc_up: float, acc_down: float,
          dt: float) -> tuple[float, float]:
    """Velocity at end of step and its time-average over the step (exact for linear ramps).

    ``acc_up`` applies while |v| increases away from 0, ``acc_down`` while it moves toward 0.
    A sign change is split at 0: brake with ``acc_down`` to 0, then accelerate with ``acc_up``.
    """
    t_left = dt
    v = v0
    area = 0.0
    for _ in range(2):
        if t_left <= 0.0 or v == target:
            break
        toward_zero = (v > 0.0 and target < v) or (v < 0.0 and target > v)
        acc = acc_down if toward_zero else acc_up
        # in this phase we stop at the target or at 0 (if crossing sign)
        stop = target
        if toward_zero and (target > 0.0) != (v > 0.0) and target != 0.0:
            stop = 0.0
        t_need = abs(stop - v) / acc
        tau = min(t_need, t_left)
        v_end = stop if tau == t_need else v + math.copysign(acc * tau, stop - v)
        area += 0.5 * (v + v_end) * tau
        t_left -= tau
        v = v_end
    area += v * t_left
    return v, area / dt


class DiffDrive:
    """Acceleration-limited differential drive: ``step(state, cmd, dt) -> RobotState``."""

    def __init__(self, limits: RobotLimits | None = None) -> None:
        self.limits = limits if limits is not None else RobotLimits()

    def ramp(self, state: RobotState, cmd: Twist2D, dt: float) -> tuple[float, float, float, float]:
        """(v_end, w_end, v_avg, w_avg) after dt s of ramping toward the clamped command."""
        if not dt > 0.0:
            raise ValueError(f"dt must be > 0 s, got {dt}")
        target, _ = self.limits.clamp(cmd)
        lim = self.limits
        v1, va = _ramp(state.v, target.v, lim.acc_v, lim.dec_v, dt)
        w1, wa = _ramp(state.w, target.w, lim.acc_w, lim.acc_w, dt)
        return v1, w1, va, wa

    def step(self, state: RobotState, cmd: Twist2D, dt: float) -> RobotState:
        """Advance dt seconds: ramp velocities, then integrate the pose along one arc."""
        v1, w1, va, wa = self.ramp(state, cmd, dt)
        return RobotState(integrate_arc(state.pose, va, wa, dt), v1, w1)
