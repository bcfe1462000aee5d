"""Laser ray casting vs analytic geometry."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest
from pydantic import ValidationError

from ocu_server.geometry import Pose2D
from ocu_server.sim.laser import Laser, LaserConfig, LaserScan, grid_faces, quantise_ranges
from ocu_server.sim.synthetic import empty_map, fill_disc, maze_map, square_room


def room_ranges(ox: float, oy: float, angles: npt.NDArray[np.float64],
                size: float) -> npt.NDArray[np.float64]:
    """Exact distance from (ox, oy) inside [0, size]^2 to its walls along world angles."""
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (size - ox) / c, np.where(c < 0, -ox / c, np.inf))
        ty = np.where(s > 0, (size - oy) / s, np.where(s < 0, -oy / s, np.inf))
    return np.minimum(tx, ty)


def test_config_angles_follow_ros_convention() -> None:
    cfg = LaserConfig()
    a = cfg.angles()
    assert cfg.num_beams == 1081 == a.size
    assert a[0] == pytest.approx(-math.radians(135.0))
    assert a[-1] == pytest.approx(math.radians(135.0))
    assert np.diff(a) == pytest.approx(np.full(1080, math.radians(0.25)))
    assert a[540] == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValidationError):
        LaserConfig(range_min=5.0, range_max=1.0)


def test_square_room_all_beams_match_geometry() -> None:
    m = square_room(4.0)
    laser = Laser(m)
    for pose in (Pose2D(2.0, 2.0, 0.0), Pose2D(1.1, 2.9, 0.7), Pose2D(3.3, 0.6, -2.5)):
        r = laser.scan(pose)
        ox, oy = laser.config.origin(pose)
        expect = room_ranges(ox, oy, pose.theta + laser.config.angles(), 4.0)
        assert r == pytest.approx(expect, abs=1e-6)


def test_known_beams_and_mount_offset() -> None:
    laser = Laser(square_room(4.0))
    cfg = laser.config
    r = laser.scan(Pose2D(2.0, 2.0, 0.0))
    # laser origin 0.15 m behind the centre: (1.85, 2.0)
    assert cfg.origin(Pose2D(2.0, 2.0, 0.0)) == pytest.approx((1.85, 2.0))
    assert r[540] == pytest.approx(2.15)  # straight ahead to x = 4
    assert r[540 + 360] == pytest.approx(2.0)  # +90 deg to y = 4
    assert r[540 - 360] == pytest.approx(2.0)  # -90 deg to y = 0
    assert r[540 + 180] == pytest.approx(2.0 / math.sin(math.pi / 4))  # +45 deg: y = 4 first
    # heading +y: the laser sits at (2, 1.85)
    r = laser.scan(Pose2D(2.0, 2.0, math.pi / 2))
    assert r[540] == pytest.approx(2.15)
    assert r[540 + 360] == pytest.approx(2.0)  # pointing -x
    # a mount offset sideways
    lat = Laser(square_room(4.0), LaserConfig(mount_x=0.0, mount_y=0.5))
    assert lat.scan(Pose2D(2.0, 2.0, 0.0))[540 + 360] == pytest.approx(1.5)


def test_circular_pillar() -> None:
    m = empty_map(6.0, 6.0)
    fill_disc(m, 3.0, 3.0, 0.5)
    cfg = LaserConfig(mount_x=0.0)
    laser = Laser(m, cfg)
    r = laser.scan(Pose2D(1.0, 3.0, 0.0))
    a = cfg.angles()
    d = 2.0
    hit = np.abs(np.sin(a)) * d < 0.5 - 0.05  # clearly hits (more than 2 cells inside)
    miss = (np.abs(np.sin(a)) * d > 0.5 + 0.05) | (np.cos(a) < 0)
    expect = d * np.cos(a) - np.sqrt(np.maximum(0.25 - (d * np.sin(a)) ** 2, 0.0))
    assert hit.sum() > 50
    # a rasterised disc differs from the true circle by < 1 cell along the beam near the axis
    central = np.abs(np.sin(a)) * d < 0.3
    assert r[central] == pytest.approx(expect[central], abs=0.03)
    assert np.all(r[hit] < d)  # every clearly-hitting beam returns from the pillar
    assert np.all(r[miss] == cfg.range_max)
    assert r[540] == pytest.approx(1.5, abs=0.0125 + 1e-9)


def test_nothing_hit_gives_range_max_and_out_of_map() -> None:
    laser = Laser(empty_map(3.0, 3.0))
    assert np.all(laser.scan(Pose2D(1.5, 1.5, 0.3)) == 30.0)
    assert np.all(laser.scan(Pose2D(-5.0, 1.5, 0.0)) == 30.0)  # off the grid: empty space
    short = Laser(square_room(4.0), LaserConfig(range_max=2.0, mount_x=0.0))
    r = short.scan(Pose2D(2.0, 2.0, 0.0))
    assert np.all(r <= 2.0)
    assert r[540] == 2.0  # wall exactly at range_max
    assert np.all(r[:100] == 2.0)  # diagonal-ish beams beyond range


def test_laser_inside_obstacle_returns_range_min() -> None:
    m = square_room(4.0)
    cfg = LaserConfig(mount_x=0.0)
    assert np.all(Laser(m, cfg).scan(Pose2D(-0.05, 2.0, 0.0)) == cfg.range_min)


def test_matches_dense_sampling_in_maze() -> None:
    m = maze_map()
    laser = Laser(m)
    cfg = laser.config
    rng = np.random.default_rng(3)
    occ = m.occupied
    checked = 0
    while checked < 4:
        x, y = rng.uniform(0.3, 10.4), rng.uniform(0.3, 13.2)
        if m.value_at(x, y) != 0:
            continue
        pose = Pose2D(x, y, rng.uniform(-math.pi, math.pi))
        ox, oy = cfg.origin(pose)
        if m.value_at(ox, oy) != 0:
            continue
        checked += 1
        r = laser.scan(pose)
        beams = np.arange(0, 1081, 7)
        ang = pose.theta + cfg.angles()[beams]
        s = np.arange(0.0, 16.0, 0.002)
        px = ox + s[None, :] * np.cos(ang)[:, None]
        py = oy + s[None, :] * np.sin(ang)[:, None]
        ix, iy = m.world_to_cell(px, py)
        inb = m.in_bounds(ix, iy)
        hit = np.zeros(px.shape, dtype=bool)
        hit[inb] = occ[iy[inb], ix[inb]]
        first = np.where(hit.any(axis=1), s[np.argmax(hit, axis=1)], cfg.range_max)
        # the exact caster never sees farther than sampling (it also catches corner clips)
        assert np.all(r[beams] <= first + 1e-9)
        close = np.abs(r[beams] - first) <= 0.002 + 1e-9
        assert close.mean() > 0.97


def test_faces_are_merged_segments() -> None:
    f = grid_faces(square_room(4.0))
    # a closed square wall ring: 4 outer + 4 inner long faces
    assert f.count == 8
    assert np.all(f.hi - f.lo >= 4.0 - 1e-9)


def test_scan_dataclass_and_quantisation() -> None:
    laser = Laser(square_room(4.0))
    scan = laser.make_scan(1.5, Pose2D(2.0, 2.0, 0.0))
    assert isinstance(scan, LaserScan)
    assert scan.t == 1.5 and scan.ranges.shape == (1081,)
    assert scan.angle_min == pytest.approx(-math.radians(135))
    q = scan.quantised()
    assert q.dtype == np.uint16
    assert q[540] == 215
    assert np.all(np.abs(q * 0.01 - scan.ranges) <= 0.005 + 1e-9)
    assert quantise_ranges(np.array([30.0, 1e9, np.nan]), 0.01).tolist() == [3000, 65535, 0]


def test_unknown_cells_are_transparent() -> None:
    m = square_room(4.0)
    m.data[:, m.world_to_cell(3.0, 0.0)[0]] = -1  # a column of unknown cells at x ~ 3
    r = Laser(m, LaserConfig(mount_x=0.0)).scan(Pose2D(2.0, 2.0, 0.0))
    assert r[540] == pytest.approx(2.0)
