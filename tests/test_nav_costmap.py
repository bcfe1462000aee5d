"""Costmaps: costmap_2d inflation values, static layer, rolling local costmap from a laser."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_testlib import LASER_ANGLES, MOUNT, box_map, raycast

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D
from ocu_server.nav.costmap import (
    INSCRIBED,
    LETHAL,
    NO_INFORMATION,
    P3DX_FOOTPRINT,
    CostmapConfig,
    LocalCostmap,
    StaticCostmap,
    circumscribed_radius,
    inflate,
    inscribed_radius,
)

RES = 0.025


def test_footprint_radii() -> None:
    assert inscribed_radius(P3DX_FOOTPRINT) == pytest.approx(0.21)
    assert circumscribed_radius(P3DX_FOOTPRINT) == pytest.approx(math.hypot(0.23, 0.21))


def test_inflation_values_follow_costmap_2d() -> None:
    obs = np.zeros((81, 81), dtype=np.bool_)
    obs[40, 40] = True
    cost, dist = inflate(obs, RES, 0.21, 0.55, 10.0)
    row = cost[40, 40:]
    assert row[0] == LETHAL
    # cells 1..8 (0.025..0.2 m) are inside the inscribed radius
    assert np.all(row[1:9] == INSCRIBED)
    for k in range(9, 23):  # 0.225 .. 0.55 m: floor(252 exp(-10 (d - 0.21)))
        assert row[k] == math.floor(252 * math.exp(-10.0 * (k * RES - 0.21)))
    assert np.all(row[23:] == 0)
    assert dist[40, 52] == pytest.approx(12 * RES)
    # monotone non-increasing with distance, symmetric
    assert np.all(np.diff(row.astype(int)) <= 0)
    assert np.array_equal(cost, cost.T) and np.array_equal(cost, cost[::-1, ::-1])


def test_inflation_without_obstacles_is_free() -> None:
    cost, dist = inflate(np.zeros((10, 10), dtype=np.bool_), RES, 0.21)
    assert not cost.any() and np.isinf(dist).all()


def test_static_costmap_lethal_unknown_and_resampling() -> None:
    data = np.zeros((100, 100), dtype=np.int8)
    data[:, 50:52] = 100  # wall at x in [1.25, 1.30)
    data[80:, :10] = -1   # unknown corner
    m = OccupancyMap(data, RES)
    cm = StaticCostmap.from_map(m)
    assert cm.data[10, 50] == LETHAL and cm.data[10, 45] == INSCRIBED
    assert cm.data[90, 2] == NO_INFORMATION  # unknown is not free
    assert cm.data[10, 20] == 0
    lethal = StaticCostmap.from_map(m, CostmapConfig(unknown_is_lethal=True))
    assert lethal.data[90, 2] == LETHAL
    # the same world at 0.05 m is resampled to 0.025 m: the wall stays at the same place
    coarse = OccupancyMap(data[::2, ::2].copy(), 0.05)
    cm2 = StaticCostmap.from_map(coarse)
    assert cm2.resolution == RES and cm2.data.shape == (100, 100)
    assert cm2.cost_at(1.26, 0.3)[()] == LETHAL and cm2.cost_at(0.5, 0.3)[()] == 0
    # and a 0.0125 m map is down-sampled conservatively (a one-cell wall survives)
    fine = np.zeros((200, 200), dtype=np.int8)
    fine[:, 101] = 100
    cm3 = StaticCostmap.from_map(OccupancyMap(fine, 0.0125))
    assert cm3.data[50, 50] == LETHAL


def test_local_costmap_marks_clears_and_rolls() -> None:
    pillar = (2.0, 3.6, 2.2, 3.8)
    static = box_map(8.0, 6.0, [pillar])
    world = box_map(8.0, 6.0, [pillar, (4.0, 2.8, 4.3, 3.2)])  # a box the map does not know
    st = StaticCostmap.from_map(static)
    local = LocalCostmap(CostmapConfig(), st)
    pose = Pose2D(3.0, 3.0, 0.0)
    cm = local.update(pose, raycast(world, pose), LASER_ANGLES, MOUNT)
    assert cm.data.shape == (160, 160)
    assert cm.cost_at(4.01, 3.0)[()] == LETHAL      # front face of the box, seen by the laser
    assert cm.cost_at(3.85, 3.0)[()] >= INSCRIBED    # inflated
    assert cm.cost_at(3.5, 2.0)[()] == 0
    # robot moves 0.5 m: the window rolls, the mark stays at its world position
    pose2 = Pose2D(3.5, 3.2, 0.0)
    cm2 = local.update(pose2, np.empty(0), np.empty(0))
    assert cm2.origin_x != cm.origin_x
    assert cm2.cost_at(4.01, 3.0)[()] == LETHAL
    # the box is gone: a new scan clears its cells by raytracing
    cm3 = local.update(pose2, raycast(static, pose2), LASER_ANGLES, MOUNT)
    assert cm3.cost_at(4.01, 3.0)[()] == 0
    # recovery reset forgets marks; the static layer stays
    local.update(pose2, raycast(world, pose2), LASER_ANGLES, MOUNT)
    local.clear()
    cm4 = local.costmap
    assert cm4.cost_at(4.01, 3.0)[()] == 0
    assert not local.obstacles.any()
    assert cm4.cost_at(2.1, 3.7)[()] == LETHAL  # static layer underneath


def test_local_costmap_ignores_far_and_max_range_points() -> None:
    local = LocalCostmap(CostmapConfig())
    pose = Pose2D(0.0, 0.0, 0.0)
    ranges = np.full(LASER_ANGLES.shape, 30.0)
    ranges[540] = 4.5  # beyond obstacle_range
    local.update(pose, ranges, LASER_ANGLES, MOUNT)
    assert not local.obstacles.any()
    ranges[540] = 1.0
    local.update(pose, ranges, LASER_ANGLES, MOUNT)
    assert local.obstacles.sum() == 1
    assert local.costmap.cost_at(0.86, 0.0)[()] == LETHAL


def test_footprint_clearing_removes_marks_under_the_robot() -> None:
    pose = Pose2D(0.0, 0.0, 0.3)
    ranges = np.full(LASER_ANGLES.shape, 30.0)
    ranges[[540, 100, 980]] = [0.2, 0.1, 1.5]  # two noisy readings inside the footprint
    local = LocalCostmap(CostmapConfig())
    local.update(pose, ranges, LASER_ANGLES, MOUNT)
    assert local.obstacles.sum() == 1  # only the 1.5 m reading survives
    keep = LocalCostmap(CostmapConfig(footprint_clearing_enabled=False))
    keep.update(pose, ranges, LASER_ANGLES, MOUNT)
    assert keep.obstacles.sum() == 3
