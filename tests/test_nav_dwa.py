"""DWA (base_local_planner, dwa: true): the window consequences of EMICS.md, goal handling,
footprint collision checks, escape."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_testlib import box_map, footprint_hits

from ocu_server.geometry import Pose2D
from ocu_server.nav.costmap import StaticCostmap
from ocu_server.nav.dwa import DwaConfig, DwaPlanner
from ocu_server.nav.navigator import Navigator, expert_config

CORRIDOR = box_map(10.0, 3.0, [])
COSTMAP = StaticCostmap.from_map(CORRIDOR)


def line(x0: float, x1: float, y: float = 1.5) -> np.ndarray:
    xs = np.arange(x0, x1, 0.05)
    return np.column_stack([np.append(xs, x1), np.full(xs.size + 1, y)])


def test_from_standstill_the_window_is_exactly_min_vel_x() -> None:
    dwa = DwaPlanner()
    cmd, valid, dbg = dwa.compute(Pose2D(2.0, 1.5, 0.0), 0.0, 0.0, line(2.0, 9.0), COSTMAP)
    assert valid
    assert dbg.window == pytest.approx((0.1, 0.1, -0.2, 0.2))
    assert cmd.v == pytest.approx(0.1)
    assert abs(cmd.w) <= 0.2 + 1e-9


def test_expert_from_standstill_asks_for_min_vel_x() -> None:
    """EMICS: an idle robot with a goal straight ahead gives a raw error of 0.1 m/s."""
    nav = Navigator(CORRIDOR, expert_config())
    start = Pose2D(2.0, 1.5, 0.0)
    assert nav.set_goal(Pose2D(8.0, 1.5, 0.0), start) == "active"
    for tick in range(5):  # the robot does not move: the expert keeps asking for 0.1 m/s
        cmd = nav.update(0.1 * tick, start, 0.0, 0.0, None)
        assert cmd.v >= 0.1 - 1e-12
        assert min(abs(cmd.v - 0.0), 0.1) == pytest.approx(0.1)


@pytest.mark.parametrize("v", [0.1, 0.15, 0.25, 0.3, 0.35, 0.4])
def test_while_following_the_path_it_asks_about_v_plus_minus_005(v: float) -> None:
    dwa = DwaPlanner()
    cmd, valid, dbg = dwa.compute(Pose2D(2.0, 1.5, 0.0), v, 0.0, line(2.0, 9.0), COSTMAP)
    assert valid
    v_min, v_max = dbg.window[:2]
    assert v_min == pytest.approx(max(0.1, v - 0.05))
    assert v_max == pytest.approx(min(0.4, max(v + 0.05, 0.1)))
    assert abs(cmd.v - v) <= 0.05 + 1e-9
    # free corridor, goal ahead: (nearly) as fast as allowed; end points are scored by cell,
    # and ties go to the slower sample as in the original's loop
    assert cmd.v >= min(v, 0.4) - 1e-9
    assert cmd.v >= v_max - 2.0 * (v_max - v_min) / 12.0 - 1e-9


@pytest.mark.parametrize(("theta", "v"), [(math.pi, 0.0), (math.pi, 0.3), (2.5, 0.2),
                                          (-2.0, 0.1)])
def test_heading_the_wrong_way_it_asks_to_stop_and_turn(theta: float, v: float) -> None:
    dwa = DwaPlanner()
    cmd, valid, _ = dwa.compute(Pose2D(4.0, 1.5, theta), v, 0.0, line(4.0, 9.0), COSTMAP)
    assert valid
    assert cmd.v == 0.0
    assert abs(cmd.w) >= 0.4 - 1e-9


def test_near_the_goal_v_max_is_d_goal_over_sim_time() -> None:
    dwa = DwaPlanner()
    _, _, dbg = dwa.compute(Pose2D(8.5, 1.5, 0.0), 0.4, 0.0, line(8.5, 9.0), COSTMAP)
    assert dbg.window[1] == pytest.approx(0.5 / 1.5)
    _, _, dbg = dwa.compute(Pose2D(8.9, 1.5, 0.0), 0.0, 0.0, line(8.9, 9.12), COSTMAP)
    assert dbg.window[:2] == pytest.approx((0.1, 0.1))  # never below min_vel_x


def test_goal_tolerance_stop_then_rotate_then_reached() -> None:
    dwa = DwaPlanner()
    path = line(8.0, 9.0)
    goal_theta = math.pi / 2
    # within 0.2 m and still moving: decelerate with the acceleration limits
    cmd, valid, dbg = dwa.compute(Pose2D(8.85, 1.5, 0.0), 0.2, 0.0, path, COSTMAP, goal_theta)
    assert valid and dbg.state == "stopping"
    assert cmd.v == pytest.approx(0.15) and cmd.w == 0.0
    # stopped: rotate in place towards the goal heading, at least min_in_place_vel_theta
    cmd, valid, dbg = dwa.compute(Pose2D(8.85, 1.5, 0.0), 0.0, 0.0, path, COSTMAP, goal_theta)
    assert valid and dbg.state == "rotating_to_goal"
    assert cmd.v == 0.0 and cmd.w == pytest.approx(0.4)
    # latched: drifting just outside the tolerance keeps rotating instead of driving
    cmd, valid, dbg = dwa.compute(Pose2D(8.75, 1.5, 0.5), 0.0, 0.3, path, COSTMAP, goal_theta)
    assert dbg.state == "rotating_to_goal" and cmd.v == 0.0 and cmd.w > 0.0
    # heading within 0.09 rad: reached, zero command
    cmd, valid, dbg = dwa.compute(Pose2D(8.75, 1.5, goal_theta - 0.08), 0.0, 0.3, path,
                                  COSTMAP, goal_theta)
    assert valid and dbg.state == "reached" and cmd.v == 0.0 and cmd.w == 0.0
    # without latching, the same pose outside the tolerance drives again
    unlatched = DwaPlanner(DwaConfig(latch_xy_goal_tolerance=False))
    unlatched.compute(Pose2D(8.85, 1.5, 0.0), 0.0, 0.0, path, COSTMAP, goal_theta)
    _, _, dbg = unlatched.compute(Pose2D(8.75, 1.5, 0.5), 0.0, 0.0, path, COSTMAP, goal_theta)
    assert dbg.state == "moving"


def test_footprint_outline_is_checked_not_only_the_centre() -> None:
    dwa = DwaPlanner()
    # centre 0.26 m from the wall face (y = 0.1): outside the inscribed radius, so the centre
    # cost is not inscribed, but the corners (0.311 m) sweep into the wall when turning
    pose = Pose2D(3.0, 0.1 + 0.26, 0.0)
    assert COSTMAP.cost_at(pose.x, pose.y)[()] < 253
    path = line(3.0, 8.0, 0.36)
    assert dwa.check(pose, 0.2, 0.0, path, COSTMAP)
    assert not dwa.check(pose, 0.0, 0.4, path, COSTMAP)
    assert not dwa.check(pose, 0.0, -0.4, path, COSTMAP)


def test_chosen_trajectory_avoids_an_obstacle_on_the_path() -> None:
    m = box_map(10.0, 3.0, [(3.2, 1.2, 3.5, 1.8)])
    cm = StaticCostmap.from_map(m)
    dwa = DwaPlanner()
    pose, v, w = Pose2D(2.0, 1.5, 0.0), 0.3, 0.0
    path = line(2.0, 9.0)  # a stale global path straight through the box
    for _ in range(40):
        cmd, valid, dbg = dwa.compute(pose, v, w, path, cm)
        assert valid
        assert dbg.best_trajectory is not None
        for x, y, th in dbg.best_trajectory[::4]:
            assert not footprint_hits(m, Pose2D(float(x), float(y), float(th)))
        # apply the command for one tick (it is within the window: no accel clipping)
        v, w = cmd.v, cmd.w
        th = pose.theta + w * 0.1
        if abs(w) > 1e-9:
            pose = Pose2D(pose.x + v / w * (math.sin(th) - math.sin(pose.theta)),
                          pose.y - v / w * (math.cos(th) - math.cos(pose.theta)), th)
        else:
            pose = Pose2D(pose.x + v * 0.1 * math.cos(th), pose.y + v * 0.1 * math.sin(th), th)
        assert not footprint_hits(m, pose)


def test_dead_end_escapes_backwards() -> None:
    # 0.56 m wide dead end: no room to turn, wall 0.3 m ahead of the centre
    m = box_map(6.0, 3.0, [(1.0, 0.0, 4.0, 1.22), (1.0, 1.78, 4.0, 3.0), (3.8, 0.0, 4.0, 3.0)])
    cm = StaticCostmap.from_map(m)
    dwa = DwaPlanner()
    pose = Pose2D(3.5, 1.5, 0.0)
    assert not footprint_hits(m, pose)
    cmd, valid, dbg = dwa.compute(pose, 0.0, 0.0, line(3.5, 3.75), cm)
    assert dbg.state == "escape" and valid
    assert cmd.v == pytest.approx(-0.1) and cmd.w == 0.0
    assert dwa.escaping
    # still in escape mode until it has moved 0.1 m: forward candidates are skipped
    _, _, dbg2 = dwa.compute(Pose2D(3.45, 1.5, 0.0), -0.1, 0.0, line(3.45, 3.75), cm)
    assert dbg2.n_candidates == 20 + 1
    dwa.compute(Pose2D(3.35, 1.5, 0.0), -0.1, 0.0, line(3.35, 3.75), cm)
    assert not dwa.escaping


def test_batched_rollouts_equal_single_ones() -> None:
    m = box_map(10.0, 3.0, [(3.2, 1.0, 3.5, 1.6)])
    cm = StaticCostmap.from_map(m).window(2.5, 1.5, 4.0)
    dwa = DwaPlanner()
    pose = Pose2D(2.5, 1.4, 0.1)
    cells, rem = dwa._path_cells(dwa.local_path(pose, line(2.5, 9.0)), cm)
    rng = np.random.default_rng(7)
    vs = np.concatenate([rng.uniform(0.1, 0.4, 30), np.zeros(5), [-0.1]])
    ws = np.concatenate([rng.uniform(-0.8, 0.8, 30), rng.uniform(-0.8, 0.8, 5), [0.0]])
    batch = dwa._evaluate(pose, vs, ws, cm, cells, rem)
    for i in range(vs.size):
        one = dwa._evaluate(pose, vs[i:i + 1], ws[i:i + 1], cm, cells, rem)
        assert one.cost[0] == pytest.approx(batch.cost[i])
        assert one.x_end[0] == pytest.approx(batch.x_end[i])
    assert (batch.cost < 0).any() and (batch.cost >= 0).any()
    # a straight rollout ends at v * (n - 1) * sim_time / n, as the original's last point
    one = dwa._evaluate(pose, np.array([0.2]), np.array([0.0]), cm, cells, rem)
    assert one.x_end[0] - pose.x == pytest.approx(0.2 * 11 / 12 * 1.5 * math.cos(0.1))


def test_robot_in_contact_can_drive_away() -> None:
    dwa = DwaPlanner()
    pose = Pose2D(0.1 + 0.215, 1.5, 0.0)  # rear edge 1.5 cm into the wall cells behind it
    assert footprint_hits(CORRIDOR, pose)
    cmd, valid, dbg = dwa.compute(pose, 0.0, 0.0, line(pose.x, 6.0), COSTMAP)
    assert valid and dbg.state == "moving" and cmd.v == pytest.approx(0.1)


def test_blocked_escape_gives_no_command_unless_configured() -> None:
    # a 0.56 m wide pocket, walls 0.3 m ahead and 0.27 m behind the centre: nothing can move
    m = box_map(6.0, 3.0, [(1.0, 0.0, 4.0, 1.22), (1.0, 1.78, 4.0, 3.0), (3.8, 0.0, 4.0, 3.0),
                           (3.0, 0.0, 3.23, 3.0)])
    cm = StaticCostmap.from_map(m)
    pose = Pose2D(3.5, 1.5, 0.0)
    assert not footprint_hits(m, pose)
    dwa = DwaPlanner()
    cmd, valid, dbg = dwa.compute(pose, 0.0, 0.0, line(3.5, 3.75), cm)
    assert not valid and dbg.state == "no_valid" and cmd.v == 0.0 and not dwa.escaping
    original = DwaPlanner(DwaConfig(escape_through_obstacles=True))
    cmd, valid, dbg = original.compute(pose, 0.0, 0.0, line(3.5, 3.75), cm)
    assert valid and dbg.state == "escape" and cmd.v == pytest.approx(-0.1)
