"""The compiled kernels of the simulated person (``ocu_server/operators/kernels.py``) reproduce
the numpy code they replace, bit for bit (the numpy references are kept next to them)."""

from __future__ import annotations

import math

import numpy as np

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D
from ocu_server.operators import kernels
from ocu_server.operators.human import HumanOperator
from ocu_server.operators.params import OperatorParams
from ocu_server.trial.types import ScanSnapshot


def _person() -> HumanOperator:
    return HumanOperator(load_arena("sim_maze"), OperatorParams(), np.random.default_rng(0))


def test_pursuit_indices_equal_numpy() -> None:
    rng = np.random.default_rng(1)
    for _ in range(400):
        n = int(rng.integers(1, 300))
        path = np.cumsum(rng.normal(0.0, 0.05, (n, 2)), axis=0) + rng.uniform(0, 10, 2)
        if rng.random() < 0.3:  # repeated points: ties of the nearest distance
            path[rng.integers(0, n, n // 3)] = path[0]
        x, y = (float(v) for v in path[rng.integers(n)] + rng.normal(0.0, 0.3, 2))
        look = float(rng.choice([0.0, 0.25, 0.6, 5.0, 100.0]))
        i0 = kernels.nearest_index(path, x, y)
        k = kernels.first_at_least(path, x, y, i0, look)
        assert (i0, k) == HumanOperator._pursuit_numpy(path, x, y, look)


def test_near_clearance_equals_numpy() -> None:
    person = _person()
    cm = person.planners.costmap
    rng = np.random.default_rng(2)
    for _ in range(300):
        n = int(rng.integers(1, 60))
        start = rng.uniform([cm.origin_x - 1.0, cm.origin_y - 1.0],
                            [cm.origin_x + cm.width * cm.resolution + 1.0,
                             cm.origin_y + cm.height * cm.resolution + 1.0])
        path = start + np.cumsum(rng.normal(0.0, 0.1, (n, 2)), axis=0)
        i0 = int(rng.integers(n))
        person._clearance_cache = None
        assert person._near_clearance(path, i0) == person._near_clearance_numpy(path, i0)


def _scans(person: HumanOperator, rng: np.random.Generator, k: int) -> list[ScanSnapshot]:
    arena = person.arena
    sm = arena.static_map
    out = []
    for i in range(k):
        pose = Pose2D(float(rng.uniform(sm.origin_x, sm.origin_x + sm.width * sm.resolution)),
                      float(rng.uniform(sm.origin_y, sm.origin_y + sm.height * sm.resolution)),
                      float(rng.uniform(-math.pi, math.pi)))
        r = rng.uniform(0.0, 12.0, 1081)
        r[rng.random(1081) < 0.05] = np.inf
        r[rng.random(1081) < 0.02] = np.nan
        r[rng.random(1081) < 0.05] = 10.0  # range_max
        out.append(ScanSnapshot(t=float(i), angle_min=-2.356194490192345,
                                angle_increment=0.004363323129985824, range_max=10.0,
                                ranges=r, laser_pose=pose))
    return out


def test_unmapped_points_equal_numpy() -> None:
    person = _person()
    rng = np.random.default_rng(3)
    found = 0
    for scan in _scans(person, rng, 200):
        got = person._unmapped_points(scan)
        with np.errstate(invalid="ignore"):  # the reference casts NaN points to cells
            ref = person._unmapped_points_numpy(scan)
        assert (got is None) == (ref is None)
        if got is not None and ref is not None:
            assert got[0].tobytes() == ref[0].tobytes() and got[1].tobytes() == ref[1].tobytes()
            found += 1
    assert found > 50


def test_new_obstacle_cells_equal_numpy() -> None:
    person = _person()
    pm = person.private_map
    sm = pm.static_map
    rng = np.random.default_rng(4)
    for scan in _scans(person, rng, 200):
        keep = np.isfinite(scan.ranges) & (rng.random(1081) < 0.5)
        r = scan.ranges[keep]
        a = scan.laser_pose.theta + (scan.angle_min + scan.angle_increment
                                     * np.arange(1081))[keep]
        codes = kernels.new_obstacle_cells(r, np.cos(a), np.sin(a), scan.laser_pose.x,
                                           scan.laser_pose.y, pm.clearance, sm.origin_x,
                                           sm.origin_y, sm.resolution, pm.wall_margin)
        ref = pm._new_cells_numpy(r, a, scan.laser_pose.x, scan.laser_pose.y)
        assert np.array_equal(np.unique(codes), ref)


def test_warm_up_once() -> None:
    kernels.warm_up()
    assert kernels.warm_up() == 0.0


def test_trig_kernels_equal_the_numpy_trig_paths() -> None:
    """The person's ``*_trig`` kernels (sines and cosines compiled, used where that equals
    numpy: ``libm.compiled_trig_is_numpy``) against the numpy-trigonometry paths: the
    unmapped scan points and, over a sequence of scans, the obstacle cells the private map
    marks."""
    from ocu_server.sim import libm

    if not libm.compiled_trig_is_numpy():
        return  # the numpy paths are in use here (tested above)
    a, b = _person(), _person()
    b._compiled_trig = False
    b.private_map._compiled_trig = False
    assert a._compiled_trig and a.private_map._compiled_trig
    rng = np.random.default_rng(9)
    scans = _scans(a, rng, 300)
    for scan in scans:
        ga, gb = a._unmapped_points(scan), b._unmapped_points(scan)
        assert (ga is None) == (gb is None)
        if ga is not None and gb is not None:
            assert ga[0].tobytes() == gb[0].tobytes() and ga[1].tobytes() == gb[1].tobytes()
    marked = 0
    for scan in scans:
        # view range 10 m > range_max - 1e-6 for some scans: both limits are exercised
        assert a.private_map.observe(scan, False) == b.private_map.observe(scan, False)
        marked += a.private_map.marked_cells
    assert a.private_map.map.data.tobytes() == b.private_map.map.data.tobytes()
    assert marked > 0
