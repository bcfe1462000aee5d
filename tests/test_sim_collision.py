"""Footprint collision and the non-tunnelling body with collision episodes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.sim.collision import CONTACT_MARGIN_M, Body, CollisionWorld
from ocu_server.sim.kinematics import DiffDrive, RobotState
from ocu_server.sim.synthetic import empty_map, fill_rect, maze_map

WALL_X = 3.0


def wall_world() -> CollisionWorld:
    """A 6 x 4 m map with a wall occupying x in [3.0, 3.1]."""
    m = empty_map(6.0, 4.0)
    fill_rect(m, WALL_X + 1e-9, 0.0, WALL_X + 0.1, 4.0)
    return CollisionWorld(m)


def make_body(cw: CollisionWorld, pose: Pose2D, cooldown_s: float = 0.5) -> Body:
    return Body(cw, DiffDrive(cw.limits), RobotState(pose), cooldown_s=cooldown_s)


def test_footprint_against_wall_analytic() -> None:
    cw = wall_world()
    # front edge at x + 0.22
    assert not cw.footprint_collides(Pose2D(WALL_X - 0.22 - 0.005, 2.0, 0.0))
    assert cw.footprint_collides(Pose2D(WALL_X - 0.22 + 0.005, 2.0, 0.0))
    # facing +y the side (0.21) faces the wall
    assert not cw.footprint_collides(Pose2D(WALL_X - 0.21 - 0.005, 2.0, math.pi / 2))
    assert cw.footprint_collides(Pose2D(WALL_X - 0.21 + 0.005, 2.0, math.pi / 2))
    # backwards: the rear edge is 0.23 behind
    assert cw.footprint_collides(Pose2D(WALL_X - 0.23 + 0.005, 2.0, math.pi))
    # rotated 45 deg: the far corner reaches x + 0.22 cos45 + 0.21 sin45
    reach = (0.22 + 0.21) * math.sqrt(0.5)
    assert not cw.footprint_collides(Pose2D(WALL_X - reach - 0.005, 2.0, math.pi / 4))
    assert cw.footprint_collides(Pose2D(WALL_X - reach + 0.005, 2.0, math.pi / 4))
    # margin: 1 cm contact band
    p = Pose2D(WALL_X - 0.22 - 0.005, 2.0, 0.0)
    assert cw.footprint_collides(p, margin=0.01)
    assert not cw.footprint_collides(p, margin=0.004)
    # off the grid counts as an obstacle
    assert cw.footprint_collides(Pose2D(0.1, 2.0, 0.0))


def test_narrow_phase_matches_dense_point_sampling() -> None:
    m = maze_map()
    cw = CollisionWorld(m)
    rng = np.random.default_rng(1)
    u, v = np.meshgrid(np.linspace(-0.23, 0.22, 91), np.linspace(-0.21, 0.21, 85))
    pts = np.stack((u.ravel(), v.ravel()), axis=1)
    agree = 0
    for _ in range(300):
        pose = Pose2D(rng.uniform(0.5, 10.2), rng.uniform(0.5, 13.0), rng.uniform(-3.1, 3.1))
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        wx = pose.x + c * pts[:, 0] - s * pts[:, 1]
        wy = pose.y + s * pts[:, 0] + c * pts[:, 1]
        ix, iy = m.world_to_cell(wx, wy)
        sampled = bool(m.occupied[iy, ix].any())
        exact = cw.footprint_collides(pose)
        # sampling can only miss overlaps (thin slivers), never invent them
        assert exact or not sampled
        agree += exact == sampled
    assert agree >= 295


def test_body_never_passes_through_wall_and_counts_one_episode() -> None:
    cw = wall_world()
    body = make_body(cw, Pose2D(1.5, 2.0, 0.0))
    contacts = 0
    for _ in range(20 * 15):  # push against the wall for ~10 s after reaching it
        r = body.step(Twist2D(0.4, 0.0), 0.05)
        assert r.state.pose.x + 0.22 <= WALL_X + 1e-9
        contacts += r.contact
    assert body.collisions == 1
    assert contacts > 150
    assert body.state.pose.x == pytest.approx(WALL_X - 0.22, abs=0.002)
    assert body.state.v == 0.0 and body.state.w == 0.0


def test_episode_restarts_only_after_release_time() -> None:
    cw = wall_world()
    body = make_body(cw, Pose2D(WALL_X - 0.30, 2.0, 0.0))
    news = []

    def run(cmd: Twist2D, seconds: float) -> None:
        for _ in range(round(seconds / 0.05)):
            news.append(body.step(cmd, 0.05).new_collision)

    run(Twist2D(0.4, 0.0), 2.0)  # hit
    assert body.collisions == 1 and body.in_contact
    run(Twist2D(-0.4, 0.0), 0.2)  # brief back-off (< 0.5 s out of contact)
    run(Twist2D(0.4, 0.0), 2.0)  # hit again: same episode
    assert body.collisions == 1
    run(Twist2D(-0.4, 0.0), 1.5)  # well away for > 0.5 s
    assert not body.in_contact and not body.in_episode
    run(Twist2D(0.4, 0.0), 3.0)
    assert body.collisions == 2
    assert sum(news) == 2


def test_no_tunnelling_through_thin_wall_with_large_step() -> None:
    m = empty_map(6.0, 4.0)
    fill_rect(m, 3.0 + 1e-9, 0.0, 3.025, 4.0)  # one cell thick
    cw = CollisionWorld(m)
    body = Body(cw, DiffDrive(), RobotState(Pose2D(2.0, 2.0, 0.0), 0.4, 0.0))
    r = body.step(Twist2D(0.4, 0.0), 5.0)  # would move 2 m in one step
    assert r.blocked and r.contact and r.new_collision
    assert r.state.pose.x + 0.22 <= 3.0 + 1e-9
    assert r.state.pose.x + 0.22 > 3.0 - 0.01


def test_turning_into_wall_is_blocked() -> None:
    cw = wall_world()
    # beside the wall facing +y: spinning swings a corner into the wall
    body = make_body(cw, Pose2D(WALL_X - 0.25, 2.0, math.pi / 2))
    for _ in range(40):
        body.step(Twist2D(0.0, 0.8), 0.05)
        assert not cw.footprint_collides(body.state.pose)
    assert body.collisions == 1


def test_spawned_overlapping_does_not_move_and_counts() -> None:
    cw = wall_world()
    body = make_body(cw, Pose2D(WALL_X - 0.1, 2.0, 0.0))
    r = body.step(Twist2D(0.4, 0.0), 0.05)
    assert r.blocked and r.contact and r.new_collision
    assert r.state.pose == Pose2D(WALL_X - 0.1, 2.0, 0.0)
    # backing out of the overlap is allowed once the end pose is free
    for _ in range(60):
        body.step(Twist2D(-0.4, 0.0), 0.05)
    assert not cw.footprint_collides(body.state.pose)
    assert body.collisions == 1


def test_two_disc_broad_phase_changes_no_penetration() -> None:
    """The two-disc broad phase only skips narrow phases that return exactly 0: poses all over
    sim_maze (near and touching walls), margins 0 and the contact margin."""
    world = load_arena("sim_maze").world
    cw = CollisionWorld(world)
    ref = CollisionWorld(world)
    ref._discs_clear = lambda pose, margin: False  # type: ignore[method-assign]
    rng = np.random.default_rng(0)
    skipped = 0
    for _ in range(20000):
        pose = Pose2D(float(rng.uniform(world.origin_x, world.origin_x + world.width
                                        * world.resolution)),
                      float(rng.uniform(world.origin_y, world.origin_y + world.height
                                        * world.resolution)),
                      float(rng.uniform(-math.pi, math.pi)))
        for margin in (0.0, CONTACT_MARGIN_M):
            assert cw.penetration(pose, margin) == ref.penetration(pose, margin)
            skipped += cw._discs_clear(pose, margin) and cw.clearance(pose) <= (
                cw.radius + margin + math.sqrt(2.0) * world.resolution)
    assert skipped > 500
