"""Drifting odometry (AMCL diff model in reverse)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocu_server.geometry import Pose2D, wrap_angle
from ocu_server.sim.odometry import Odometry, OdometryNoise, decompose


def square_path(n: int = 400) -> list[Pose2D]:
    out = []
    for k in range(n):
        s = 4.0 * k / n
        leg, f = int(s), s - int(s)
        pts = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (0.0, 0.0)]
        (x0, y0), (x1, y1) = pts[leg], pts[leg + 1]
        out.append(Pose2D(x0 + f * (x1 - x0), y0 + f * (y1 - y0), wrap_angle(leg * math.pi / 2)))
    return out


def test_decompose_roundtrip_and_reverse() -> None:
    r1, t, r2 = decompose(Pose2D(0, 0, 0), Pose2D(1.0, 1.0, math.pi / 2))
    assert (r1, t, r2) == pytest.approx((math.pi / 4, math.sqrt(2), math.pi / 4))
    r1, t, r2 = decompose(Pose2D(0, 0, 0), Pose2D(-0.1, 0.0, 0.0))  # backwards
    assert (r1, t, r2) == pytest.approx((0.0, -0.1, 0.0))


def test_zero_noise_reproduces_truth() -> None:
    zero = OdometryNoise(alpha1=0, alpha2=0, alpha3=0, alpha4=0)
    odo = Odometry(np.random.default_rng(0), zero)
    for p in square_path():
        o = odo.update(p)
    assert o.as_tuple() == pytest.approx(p.as_tuple(), abs=1e-9)


def test_odometry_drifts_and_is_deterministic() -> None:
    path = square_path()
    ends = []
    for seed in (0, 0, 1):
        odo = Odometry(np.random.default_rng(seed))
        for p in path:
            odo.update(p)
        ends.append(odo.pose)
    assert ends[0] == ends[1]
    assert ends[0] != ends[2]
    err = ends[0].distance_to(path[-1])
    assert 1e-4 < err < 1.0  # small drift over an ~8 m loop


def test_odometry_frame_can_start_elsewhere() -> None:
    zero = OdometryNoise(alpha1=0, alpha2=0, alpha3=0, alpha4=0)
    odo = Odometry(np.random.default_rng(0), zero,
                   start=Pose2D(0.0, 0.0, 0.0))
    odo.update(Pose2D(5.0, 5.0, math.pi / 2))
    o = odo.update(Pose2D(5.0, 6.0, math.pi / 2))  # 1 m forward in the robot frame
    assert o.as_tuple() == pytest.approx((1.0, 0.0, 0.0), abs=1e-9)
