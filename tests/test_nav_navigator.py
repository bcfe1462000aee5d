"""Navigator (move_base-like): closed loops, doors, laser-only obstacles, abort, recovery."""

from __future__ import annotations

import math

import numpy as np
import pytest
from nav_testlib import box_map, drive, footprint_hits

from ocu_server.geometry import Pose2D
from ocu_server.nav.navigator import (
    GoalStatus,
    Navigator,
    NavigatorConfig,
    autonomy_config,
    expert_config,
)

# 6 x 6 m maze: two walls with gaps on alternate sides force an S-shaped route
MAZE = box_map(6.0, 6.0, [(0.0, 2.0, 4.5, 2.1), (1.5, 4.0, 6.0, 4.1)])


@pytest.mark.parametrize("laser", [False, True])
def test_closed_loop_reaches_the_goal_in_a_maze(laser: bool) -> None:
    cfg = autonomy_config() if laser else expert_config()
    nav = Navigator(MAZE, cfg)
    goal = Pose2D(1.0, 5.0, math.pi / 2)
    pose, poses, ticks = drive(nav, MAZE, Pose2D(1.0, 1.0, 0.0), goal, laser=laser)
    assert nav.status == GoalStatus.SUCCEEDED, nav.status_reason
    assert pose.distance_to(goal) <= 0.2 + 0.02
    assert abs(math.remainder(pose.theta - goal.theta, 2 * math.pi)) <= 0.09 + 0.05
    assert not any(footprint_hits(MAZE, p) for p in poses[::2])
    assert ticks < 900  # ~12 m of route at up to 0.4 m/s
    assert nav.update(ticks * 0.1 + 0.1, pose, 0.0, 0.0).v == 0.0  # idle after success
    assert nav.path is None


def test_passes_through_a_one_metre_door() -> None:
    m = box_map(6.0, 4.0, [(2.95, 0.0, 3.05, 1.5), (2.95, 2.5, 3.05, 4.0)])  # door y 1.5..2.5
    nav = Navigator(m, expert_config())
    goal = Pose2D(5.0, 3.2, 0.0)
    _, poses, _ = drive(nav, m, Pose2D(1.0, 0.8, 0.0), goal)
    assert nav.status == GoalStatus.SUCCEEDED, nav.status_reason
    xs = np.array([p.x for p in poses])
    assert xs.min() < 2.5 and xs.max() > 3.5
    assert not any(footprint_hits(m, p) for p in poses)


def test_avoids_an_obstacle_seen_only_by_the_laser() -> None:
    static = box_map(10.0, 3.0, [])
    world = box_map(10.0, 3.0, [(4.0, 1.1, 4.4, 1.9)])  # on the straight path, not in the map
    nav = Navigator(static, autonomy_config())
    goal = Pose2D(8.0, 1.5, 0.0)
    pose, poses, _ = drive(nav, world, Pose2D(1.5, 1.5, 0.0), goal, laser=True)
    assert nav.status == GoalStatus.SUCCEEDED, nav.status_reason
    assert not any(footprint_hits(world, p) for p in poses)
    assert pose.distance_to(goal) <= 0.22


def test_aborts_at_once_on_unreachable_or_invalid_goals() -> None:
    walled = box_map(6.0, 4.0, [(3.5, 1.0, 5.5, 1.1), (3.5, 3.0, 5.5, 3.1),
                                (3.5, 1.0, 3.6, 3.1), (5.4, 1.0, 5.5, 3.1)])
    nav = Navigator(walled, autonomy_config())
    start = Pose2D(1.0, 2.0, 0.0)
    assert nav.set_goal(Pose2D(4.5, 2.0), start) == GoalStatus.ABORTED
    assert "no path" in nav.status_reason
    assert nav.update(0.0, start, 0.0, 0.0).v == 0.0
    assert nav.set_goal(Pose2D(3.55, 2.0), start) == GoalStatus.ABORTED
    assert nav.status_reason == "goal in an obstacle"
    assert nav.set_goal(Pose2D(-1.0, 2.0), start) == GoalStatus.ABORTED
    # without a known pose the reachability is checked on the first update
    fresh = Navigator(walled, expert_config())
    assert fresh.set_goal(Pose2D(4.5, 2.0)) == GoalStatus.ACTIVE and fresh.path is None
    assert fresh.update(0.0, start, 0.0, 0.0).v == 0.0
    assert fresh.status == GoalStatus.ABORTED and "no path" in fresh.status_reason
    ok = Navigator(walled, expert_config())
    assert ok.set_goal(Pose2D(2.5, 2.0)) == GoalStatus.ACTIVE
    assert ok.update(0.0, start, 0.0, 0.0).v > 0.0 and ok.path is not None


def test_resuming_after_a_pause_replans_from_the_new_pose() -> None:
    """The trial only updates the autonomy while it is in control: after a teleop spell the
    robot is elsewhere, the patience clocks restart and the path starts at the robot."""
    cfg = autonomy_config().model_copy(update={"oscillation_timeout": 3.0})
    nav = Navigator(MAZE, cfg)
    start = Pose2D(1.0, 1.0, 0.0)
    nav.set_goal(Pose2D(5.0, 1.0, 0.0), start)
    nav.update(0.0, start, 0.0, 0.0)
    moved = Pose2D(2.0, 1.2, 0.0)
    nav.update(30.0, moved, 0.0, 0.0)  # 30 s later, after standing still elsewhere
    assert nav.status == GoalStatus.ACTIVE and nav.recoveries == 0
    assert nav.path is not None and nav.path[0] == pytest.approx([2.0, 1.2])
    assert nav.last_command.v > 0.0
    # laser offset given as the trial does: (mount_x, mount_y)
    ranges = np.full(1081, 30.0)
    nav.update(30.1, moved, 0.1, 0.0, (ranges, np.deg2rad(np.arange(-135, 135.01, 0.25)),
                                        (-0.15, 0.0)))
    assert nav.status == GoalStatus.ACTIVE


def test_blocked_corridor_recovers_then_aborts() -> None:
    static = box_map(10.0, 2.0, [])
    world = box_map(10.0, 2.0, [(5.0, 0.0, 5.3, 2.0)])  # wall across, unknown to the map
    cfg = autonomy_config().model_copy(update={"oscillation_timeout": 4.0, "max_recoveries": 3})
    nav = Navigator(static, cfg)
    pose, poses, _ = drive(nav, world, Pose2D(3.0, 1.0, 0.0), Pose2D(8.0, 1.0, 0.0),
                           laser=True, max_ticks=1200)
    assert nav.status == GoalStatus.ABORTED
    assert nav.recoveries == 3 and "gave up" in nav.status_reason
    assert not any(footprint_hits(world, p) for p in poses)
    assert pose.x < 5.0


def test_expert_never_stalls_and_reports_every_tick() -> None:
    m = box_map(6.0, 3.0, [(1.0, 0.0, 4.0, 1.22), (1.0, 1.78, 4.0, 3.0), (3.8, 0.0, 4.0, 3.0)])
    nav = Navigator(m, expert_config())
    stuck = Pose2D(3.5, 1.5, 0.0)  # in a dead end, facing its wall
    assert nav.set_goal(Pose2D(0.5, 1.5, 0.0), stuck) == GoalStatus.ACTIVE
    for tick in range(300):  # the robot never moves: the expert keeps answering
        cmd = nav.update(0.1 * tick, stuck, 0.0, 0.0)
        assert nav.status == GoalStatus.ACTIVE
        assert cmd.v == pytest.approx(-0.1)  # base_local_planner's escape reverse
    assert nav.recoveries == 0


def test_cancel_and_path_version() -> None:
    nav = Navigator(MAZE, NavigatorConfig(use_local_costmap=False, recovery=False))
    start = Pose2D(1.0, 1.0, 0.0)
    v0 = nav.path_version
    nav.set_goal(Pose2D(5.0, 1.0, 0.0), start)
    assert nav.path is not None and nav.path_version == v0 + 1
    assert nav.path[0] == pytest.approx([1.0, 1.0]) and nav.path[-1] == pytest.approx([5.0, 1.0])
    assert nav.update(0.0, start, 0.0, 0.0).v > 0.0
    nav.update(0.1, start, 0.0, 0.0)
    assert nav.path_version == v0 + 1  # same pose, same path: no new version
    nav.set_goal(Pose2D(1.0, 5.0, 0.0), start)
    assert nav.path_version == v0 + 2
    nav.cancel()
    assert nav.status == GoalStatus.CANCELLED
    assert nav.path is None and nav.path_version == v0 + 3
    assert nav.update(0.2, start, 0.0, 0.0).v == 0.0
