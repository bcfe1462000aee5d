"""DiffDrive vs closed-form motion; RobotLimits clamping."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.sim.kinematics import DiffDrive, RobotState, integrate_arc
from ocu_server.sim.limits import RobotLimits

DT = 0.05


def drive(state: RobotState, cmd: Twist2D, seconds: float, dt: float = DT) -> RobotState:
    dd = DiffDrive()
    for _ in range(round(seconds / dt)):
        state = dd.step(state, cmd, dt)
    return state


def test_limits_defaults_and_clamp() -> None:
    lim = RobotLimits()
    assert (lim.max_v, lim.max_reverse_v, lim.max_w) == (0.4, 0.4, 0.8)
    assert (lim.acc_v, lim.dec_v, lim.acc_w) == (0.5, 1.0, 2.0)
    assert lim.footprint[2] == (-0.23, -0.21)
    assert lim.clamp(Twist2D(0.3, -0.2)) == (Twist2D(0.3, -0.2), False)
    assert lim.clamp(Twist2D(1.0, -2.0)) == (Twist2D(0.4, -0.8), True)
    assert lim.clamp(Twist2D(-1.0, 2.0)) == (Twist2D(-0.4, 0.8), True)
    assert lim.clamp(Twist2D(math.nan, 0.1)) == (Twist2D(0.0, 0.1), True)
    assert lim.footprint_radius == pytest.approx(math.hypot(0.23, 0.21))
    with pytest.raises(ValidationError):
        RobotLimits(max_v=-1.0)
    with pytest.raises(ValidationError):
        RobotLimits(bogus=1.0)  # type: ignore[call-arg]


def test_straight_line_at_constant_speed() -> None:
    s = drive(RobotState(Pose2D(1.0, 2.0, math.pi / 6), 0.4, 0.0), Twist2D(0.4, 0.0), 2.0)
    assert s.pose.x == pytest.approx(1.0 + 0.8 * math.cos(math.pi / 6), abs=1e-12)
    assert s.pose.y == pytest.approx(2.0 + 0.8 * math.sin(math.pi / 6), abs=1e-12)
    assert s.pose.theta == pytest.approx(math.pi / 6)


def test_constant_curvature_circle() -> None:
    v, w = 0.4, 0.4
    r = v / w
    start = RobotState(Pose2D(0.0, 0.0, 0.0), v, w)
    quarter = drive(start, Twist2D(v, w), (math.pi / 2) / w, dt=math.pi / 2 / w / 80)
    # centre of the circle at (0, r): after a quarter turn the robot is at (r, r) heading +y
    assert quarter.pose.x == pytest.approx(r, abs=1e-9)
    assert quarter.pose.y == pytest.approx(r, abs=1e-9)
    assert quarter.pose.theta == pytest.approx(math.pi / 2, abs=1e-9)
    # a single big step is the same exact arc
    one = DiffDrive().step(start, Twist2D(v, w), (math.pi / 2) / w)
    assert one.pose.as_tuple() == pytest.approx(quarter.pose.as_tuple(), abs=1e-9)
    full = drive(start, Twist2D(v, w), 2 * math.pi / w, dt=2 * math.pi / w / 200)
    assert full.pose.x == pytest.approx(0.0, abs=1e-9)
    assert full.pose.y == pytest.approx(0.0, abs=1e-9)


def test_spin_in_place() -> None:
    s = drive(RobotState(Pose2D(3.0, -1.0, 0.0), 0.0, 0.8), Twist2D(0.0, 0.8), 1.0)
    assert (s.pose.x, s.pose.y) == pytest.approx((3.0, -1.0))
    assert s.pose.theta == pytest.approx(0.8)


def test_ramp_up_distance_from_rest() -> None:
    # 0 -> 0.4 m/s at 0.5 m/s^2 takes 0.8 s and 0.16 m; then 1.2 s at 0.4 m/s = 0.48 m
    s = drive(RobotState(Pose2D(0.0, 0.0, 0.0)), Twist2D(0.4, 0.0), 2.0)
    assert s.v == pytest.approx(0.4)
    assert s.pose.x == pytest.approx(0.64, abs=1e-12)
    mid = drive(RobotState(Pose2D(0.0, 0.0, 0.0)), Twist2D(0.4, 0.0), 0.4)
    assert mid.v == pytest.approx(0.2)
    assert mid.pose.x == pytest.approx(0.5 * 0.5 * 0.4**2, abs=1e-12)


def test_braking_uses_dec_limit() -> None:
    # 0.4 -> 0 at 1.0 m/s^2: 0.4 s, 0.08 m
    s = drive(RobotState(Pose2D(0.0, 0.0, 0.0), 0.4, 0.0), Twist2D(0.0, 0.0), 1.0)
    assert s.v == 0.0
    assert s.pose.x == pytest.approx(0.08, abs=1e-12)
    # a step straddling the stop point is still exact (dt = 0.3 s, stop at 0.4 s)
    dd = DiffDrive()
    st = RobotState(Pose2D(0.0, 0.0, 0.0), 0.4, 0.0)
    st = dd.step(dd.step(st, Twist2D(), 0.3), Twist2D(), 0.3)
    assert st.pose.x == pytest.approx(0.08, abs=1e-12)


def test_reversal_brakes_then_accelerates() -> None:
    # 0.4 -> 0 in 0.4 s (+0.08 m) at dec 1.0, then 0 -> -0.4 in 0.8 s (-0.16 m) at acc 0.5
    s = drive(RobotState(Pose2D(0.0, 0.0, 0.0), 0.4, 0.0), Twist2D(-0.4, 0.0), 1.2)
    assert s.v == pytest.approx(-0.4)
    assert s.pose.x == pytest.approx(0.08 - 0.16, abs=1e-12)
    # one single step covering both phases gives the same distance and end speed
    one = DiffDrive().step(RobotState(Pose2D(0.0, 0.0, 0.0), 0.4, 0.0), Twist2D(-0.4, 0.0), 1.2)
    assert one.v == pytest.approx(-0.4)
    assert one.pose.x == pytest.approx(-0.08, abs=1e-12)


def test_angular_ramp() -> None:
    s = drive(RobotState(Pose2D(0.0, 0.0, 0.0)), Twist2D(0.0, 0.8), 0.4)
    assert s.w == pytest.approx(0.8)
    assert s.pose.theta == pytest.approx(0.5 * 2.0 * 0.4**2, abs=1e-12)


def test_command_is_clamped_before_ramping() -> None:
    s = drive(RobotState(Pose2D(0.0, 0.0, 0.0)), Twist2D(5.0, -5.0), 3.0)
    assert (s.v, s.w) == pytest.approx((0.4, -0.8))


def test_integrate_arc_small_rotation_matches_limit() -> None:
    p = integrate_arc(Pose2D(0.0, 0.0, 0.3), 0.4, 1e-12, 1.0)
    assert p.x == pytest.approx(0.4 * math.cos(0.3))
    assert p.y == pytest.approx(0.4 * math.sin(0.3))
    with pytest.raises(ValueError):
        DiffDrive().step(RobotState(Pose2D(0.0, 0.0)), Twist2D(), 0.0)


@settings(max_examples=200, deadline=None)
@given(v0=st.floats(-0.4, 0.4), w0=st.floats(-0.8, 0.8), cv=st.floats(-2.0, 2.0),
       cw=st.floats(-3.0, 3.0), dt=st.floats(0.001, 0.5))
def test_velocity_changes_respect_limits(v0: float, w0: float, cv: float, cw: float,
                                         dt: float) -> None:
    lim = RobotLimits()
    s = DiffDrive(lim).step(RobotState(Pose2D(0.0, 0.0, 0.0), v0, w0), Twist2D(cv, cw), dt)
    assert -lim.max_reverse_v - 1e-12 <= s.v <= lim.max_v + 1e-12
    assert abs(s.w) <= lim.max_w + 1e-12
    assert abs(s.w - w0) <= lim.acc_w * dt + 1e-12
    # speed grows at most at acc_v and shrinks at most at dec_v
    assert abs(s.v) - abs(v0) <= lim.acc_v * dt + 1e-12
    assert abs(s.v - v0) <= lim.dec_v * dt + lim.acc_v * dt + 1e-12
    # the target is reached when it is within the allowed change
    target = lim.clamp(Twist2D(cv, cw))[0]
    if abs(target.w - w0) <= lim.acc_w * dt:
        assert s.w == pytest.approx(target.w)
