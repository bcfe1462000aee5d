"""navfn-like global planner: paths around walls, no path when walled off / in an obstacle."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_testlib import box_map

from ocu_server.geometry import Pose2D
from ocu_server.nav.costmap import INSCRIBED, StaticCostmap
from ocu_server.nav.global_planner import GlobalPlanner, GlobalPlannerConfig


def _length(p: np.ndarray) -> float:
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def test_path_goes_around_a_wall() -> None:
    # 6 x 4 m room, wall at x = 3 from y = 0 up to y = 3 (gap 3.0..3.9 at the top)
    m = box_map(6.0, 4.0, [(2.95, 0.0, 3.05, 3.0)])
    cm = StaticCostmap.from_map(m)
    gp = GlobalPlanner(cm)
    assert gp.set_goal(5.0, 1.0)
    path = gp.plan(1.0, 1.0)
    assert path is not None
    assert path[0] == pytest.approx([1.0, 1.0]) and path[-1] == pytest.approx([5.0, 1.0])
    # never through inscribed/lethal cells, and it must climb to the gap above the wall
    assert np.all(cm.cost_at(path[1:-1, 0], path[1:-1, 1]) < INSCRIBED)
    assert path[:, 1].max() > 3.0 + 0.21
    assert _length(path) > 2.0 * math.hypot(2.0, 2.2)
    # consecutive points are close (a polyline at about the planning resolution)
    assert np.hypot(*np.diff(path, axis=0).T).max() <= 0.05 + 1e-9
    # the potential is a cost-to-go: larger from farther away
    assert gp.potential is not None
    r0, c0 = gp._cell(1.0, 1.0)
    r1, c1 = gp._cell(4.5, 1.0)
    assert gp.potential[r0, c0] > gp.potential[r1, c1] > 0.0


def test_free_space_path_is_straight() -> None:
    m = box_map(8.0, 6.0, [])
    gp = GlobalPlanner(StaticCostmap.from_map(m))
    assert gp.set_goal(6.5, 4.0)
    path = gp.plan(1.5, 2.0)
    assert path is not None
    # the 8-connected grid's diagonal-then-straight zig-zag is shortcut away
    assert _length(path) == pytest.approx(math.hypot(5.0, 2.0), rel=0.01)
    u = (path[-1] - path[0]) / np.linalg.norm(path[-1] - path[0])
    d = (path[:, 0] - path[0, 0]) * u[1] - (path[:, 1] - path[0, 1]) * u[0]
    assert np.abs(d).max() < 0.05


def test_unreachable_goal_and_goal_in_obstacle() -> None:
    # goal inside a closed box
    m = box_map(6.0, 4.0, [(3.5, 1.0, 5.5, 1.1), (3.5, 3.0, 5.5, 3.1),
                           (3.5, 1.0, 3.6, 3.1), (5.4, 1.0, 5.5, 3.1)])
    gp = GlobalPlanner(StaticCostmap.from_map(m))
    assert gp.set_goal(4.5, 2.0)  # the goal cell itself is free
    assert gp.plan(1.0, 2.0) is None
    assert "no path" in gp.reason
    assert not gp.reachable(1.0, 2.0) and gp.reachable(4.4, 2.1)
    assert not gp.set_goal(3.55, 2.0)
    assert gp.reason == "goal in an obstacle"
    assert not gp.set_goal(3.55 - 0.15, 2.0)  # inscribed zone counts as an obstacle (navfn)
    assert not gp.set_goal(10.0, 2.0) and gp.reason == "goal outside the map"
    # navfn-like tolerance moves the goal to the nearest free cell
    tol = GlobalPlanner(StaticCostmap.from_map(m), GlobalPlannerConfig(goal_tolerance=0.5))
    assert tol.set_goal(3.3, 2.0)
    assert tol.plan(1.0, 2.0) is not None


def test_start_in_inscribed_zone_and_in_obstacle() -> None:
    m = box_map(6.0, 4.0, [])
    gp = GlobalPlanner(StaticCostmap.from_map(m))
    assert gp.set_goal(3.0, 2.0)
    near_wall = gp.plan(0.25, 2.0)  # 0.15 m from the wall face: inscribed, not lethal
    assert near_wall is not None and near_wall[0] == pytest.approx([0.25, 2.0])
    assert gp.plan(0.05, 2.0) is None and gp.reason == "start in an obstacle"


def test_incremental_extraction_matches_a_fresh_one() -> None:
    m = box_map(8.0, 6.0, [(2.0, 0.0, 2.1, 4.0), (4.5, 2.0, 4.6, 6.0)])
    cm = StaticCostmap.from_map(m)
    gp = GlobalPlanner(cm)
    fresh = GlobalPlanner(cm)
    assert gp.set_goal(7.0, 1.0) and fresh.set_goal(7.0, 1.0)
    p0 = gp.plan(1.0, 1.0)
    assert p0 is not None
    for i in range(5, 120, 10):
        x, y = p0[min(i, len(p0) - 1)] + np.array([0.02, -0.03])
        a, b = gp.plan(float(x), float(y)), fresh.plan(float(x), float(y))
        fresh._cache = None
        assert a is not None and b is not None
        assert _length(a) == pytest.approx(_length(b), rel=0.02, abs=0.05)
        assert a[-1] == pytest.approx([7.0, 1.0])


def test_overlay_plans_around_a_local_obstacle_and_can_be_removed() -> None:
    from ocu_server.nav.costmap import CostmapConfig, LocalCostmap

    m = box_map(10.0, 3.0, [])
    cm = StaticCostmap.from_map(m)
    gp = GlobalPlanner(cm)
    assert gp.set_goal(8.0, 1.5)
    straight = gp.plan(2.0, 1.5)
    assert straight is not None and np.abs(straight[:, 1] - 1.5).max() < 1e-6
    # a local window whose obstacle layer holds a box across the straight line
    local = LocalCostmap(CostmapConfig(), cm)
    local.update(Pose2D(3.5, 1.5, 0.0), np.empty(0), np.empty(0))
    assert local.costmap.origin_x == pytest.approx(1.5)
    assert local.costmap.origin_y == pytest.approx(-0.5)
    local._obstacles[60:100, 100:104] = True  # x 4.0..4.1, y 1.0..2.0
    window = local._rebuild()
    assert window.cost_at(4.05, 1.5)[()] == 254
    assert gp.overlay(window)
    around = gp.plan(2.0, 1.5)
    assert around is not None
    assert np.all(gp._grid_cost(around[1:-1, 0], around[1:-1, 1]) < INSCRIBED)
    assert np.abs(around[:, 1] - 1.5).max() > 0.5
    assert gp.overlay(None)
    again = gp.plan(2.0, 1.5)
    assert again is not None and np.abs(again[:, 1] - 1.5).max() < 1e-6


def test_config_is_validated() -> None:
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        GlobalPlannerConfig(plan_resolution=-1.0)
    with pytest.raises(ValidationError):
        GlobalPlannerConfig(bogus=1)  # type: ignore[call-arg]


def test_point_to_point_path_planner() -> None:
    from ocu_server.nav.planning import PathPlanner

    m = box_map(6.0, 4.0, [(2.95, 0.0, 3.05, 3.0)])
    pp = PathPlanner(m)
    a = pp.plan(1.0, 1.0, 5.0, 1.0)
    b = pp.plan(1.2, 1.0, 5.0, 1.0)  # same goal: cached potential
    assert a is not None and b is not None and a[-1] == pytest.approx([5.0, 1.0])
    assert pp.plan(1.0, 1.0, 3.0, 1.0) is None and pp.reason == "goal in an obstacle"
    assert pp.plan(1.0, 1.0, 3.0, 1.0) is None and pp.reason == "goal in an obstacle"
