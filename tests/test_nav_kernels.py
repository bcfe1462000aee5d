"""The compiled navigation kernels reproduce the numpy/scipy code they replace, bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from nav_testlib import LASER_ANGLES, MOUNT, box_map, raycast
from scipy import ndimage

from ocu_server.geometry import Pose2D
from ocu_server.nav import kernels
from ocu_server.nav.costmap import (
    SQ_FAR,
    CostmapConfig,
    LocalCostmap,
    StaticCostmap,
    _cost_table,
    inflate_sq,
)
from ocu_server.nav.dwa import DwaPlanner


def _scipy_sq(mask: np.ndarray) -> np.ndarray:
    d = ndimage.distance_transform_edt(~mask)
    return np.rint(d * d).astype(np.int64)


def test_squared_edt_equals_scipy_on_random_masks() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        h, w = (int(x) for x in rng.integers(1, 70, 2))
        mask = rng.random((h, w)) < rng.choice([0.002, 0.02, 0.2, 0.7])
        if not mask.any():
            mask[rng.integers(h), rng.integers(w)] = True
        got = kernels.squared_edt(mask)
        assert got.dtype == np.int32
        assert np.array_equal(got, _scipy_sq(mask))


def test_squared_edt_without_obstacles_is_far() -> None:
    assert (kernels.squared_edt(np.zeros((3, 4), dtype=np.bool_)) == SQ_FAR).all()


def test_inflate_window_equals_inflate_sq() -> None:
    rng = np.random.default_rng(3)
    lut = _cost_table(0.025, 0.21, 0.55, 10.0)
    for it in range(200):
        h, w = (int(x) for x in rng.integers(2, 60, 2))
        lethal = rng.random((h, w)) < rng.choice([0.0, 0.01, 0.05, 0.3])
        unknown = (rng.random((h, w)) < rng.choice([0.0, 0.01, 0.2, 0.9])) & ~lethal
        if it % 4 == 0 and w > 4:  # unknown space only behind a wall (not exposed)
            unknown[:] = False
            unknown[:, :3] = True
            lethal[:, 3] = True
            unknown &= ~lethal
        want = inflate_sq(lethal, 0.025, 0.21, 0.55, 10.0, unknown)
        got = kernels.inflate_window(lethal, unknown, lut, 0.025)
        for a, b in zip(want, got, strict=True):
            assert a.dtype == b.dtype
            assert np.array_equal(a, b)


def _maze() -> StaticCostmap:
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3)])
    return StaticCostmap.from_map(world)


@pytest.mark.parametrize("local", [False, True])
def test_compiled_rollout_scoring_equals_numpy(local: bool) -> None:
    """The compiled DWA scoring (costmaps with squared distances) and the numpy code (the
    same costmap without them) give identical costs and end points, near and away from walls,
    in the static and in the laser-marked local costmap."""
    cm = _maze()
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3),
                               (0.9, 3.0, 1.0, 3.1)])  # an unmapped box for the laser
    lc = LocalCostmap(CostmapConfig(), cm)
    dwa = DwaPlanner()
    rng = np.random.default_rng(11)
    path = np.column_stack([np.linspace(0.5, 4.5, 200), np.full(200, 0.7)])
    n_checked = n_collided = n_valid = 0
    for _ in range(40):
        pose = Pose2D(float(rng.uniform(0.35, 4.65)), float(rng.uniform(0.35, 3.65)),
                      float(rng.uniform(-math.pi, math.pi)))
        src = lc.update(pose, raycast(world, pose), LASER_ANGLES, MOUNT) if local else cm
        win = src.window(pose.x, pose.y, 4.0)
        assert win.sq_distance is not None
        plain = dataclasses.replace(win, sq_distance=None)
        cells, remaining = dwa._path_cells(dwa.local_path(pose, path), win)
        if cells.shape[0] == 0:
            continue
        v0 = float(rng.uniform(0.1, 0.3))
        vs = np.concatenate([np.repeat(np.linspace(v0, v0 + 0.1, 13), 20),
                             np.zeros(20), [-0.1]])
        ws = np.concatenate([np.tile(np.linspace(-0.8, 0.8, 20), 13),
                             np.linspace(-0.8, 0.8, 20), [0.0]])
        a = dwa._evaluate(pose, vs, ws, win, cells, remaining)
        b = dwa._evaluate(pose, vs, ws, plain, cells, remaining)
        assert np.array_equal(a.cost, b.cost)
        assert np.array_equal(a.x_end, b.x_end) and np.array_equal(a.y_end, b.y_end)
        assert np.array_equal(a.th_end, b.th_end)
        n_checked += 1
        n_collided += int(np.count_nonzero(a.cost < 0.0))
        n_valid += int(np.count_nonzero(a.cost >= 0.0))
    assert n_checked > 20 and n_collided > 100 and n_valid > 100


def test_warm_up_compiles_every_kernel() -> None:
    assert kernels.warm_up() >= 0.0
    for f in (kernels.squared_edt, kernels.inflate_window, kernels.rollout_costs,
              kernels.rollout_layout, kernels.rollout_points, kernels.path_distances):
        assert f.signatures
