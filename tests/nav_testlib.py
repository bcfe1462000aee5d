"""Test helpers for the nav tests: box maps, a tiny laser ray caster, a unicycle, closed loops."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.nav.costmap import P3DX_FOOTPRINT
from ocu_server.nav.navigator import Navigator

RES = 0.025
LASER_ANGLES = np.deg2rad(np.arange(-135.0, 135.0 + 1e-9, 0.25))  # 1081 beams
MOUNT = Pose2D(-0.15, 0.0, 0.0)

Rect = tuple[float, float, float, float]


def box_map(width: float, height: float, rects: Sequence[Rect], res: float = RES,
            border: float = 0.1) -> OccupancyMap:
    """Free ``width`` x ``height`` m map, wall border, filled rectangles (x0, y0, x1, y1) m."""
    data = np.zeros((round(height / res), round(width / res)), dtype=np.int8)
    m = OccupancyMap(data, res)
    all_rects = [*rects, (0, 0, width, border), (0, height - border, width, height),
                 (0, 0, border, height), (width - border, 0, width, height)]
    for x0, y0, x1, y1 in all_rects:
        m.data[round(y0 / res):round(y1 / res), round(x0 / res):round(x1 / res)] = 100
    return m


def raycast(world: OccupancyMap, pose: Pose2D, angles: npt.NDArray[np.float64] = LASER_ANGLES,
            max_range: float = 4.2, range_max: float = 30.0) -> npt.NDArray[np.float64]:
    """Ranges (m) of a laser at MOUNT on the robot; ``range_max`` where nothing within max_range."""
    lp = pose.compose(MOUNT.x, MOUNT.y, MOUNT.theta)
    r = np.arange(0.02, max_range, 0.7 * world.resolution)
    a = lp.theta + angles
    px = lp.x + np.cos(a)[:, None] * r[None, :]
    py = lp.y + np.sin(a)[:, None] * r[None, :]
    ix, iy = world.world_to_cell(px, py)
    inside = world.in_bounds(ix, iy)
    occ = np.zeros(px.shape, dtype=np.bool_)
    occ[inside] = world.data[iy[inside], ix[inside]] == 100
    first = np.argmax(occ, axis=1)
    return np.where(occ.any(axis=1), r[first], range_max)


def unicycle(pose: Pose2D, v: float, w: float, cmd: Twist2D, dt: float = 0.1
             ) -> tuple[Pose2D, float, float]:
    """Accel-limited (0.5 / 1.0 m/s^2, 2 rad/s^2) exact-arc unicycle step."""
    dv = cmd.v - v
    lim = (0.5 if v * dv > 0 or v == 0.0 else 1.0) * dt
    v += float(np.clip(dv, -lim, lim))
    w += float(np.clip(cmd.w - w, -2.0 * dt, 2.0 * dt))
    if abs(w) < 1e-9:
        x = pose.x + v * dt * math.cos(pose.theta)
        y = pose.y + v * dt * math.sin(pose.theta)
    else:
        x = pose.x + v / w * (math.sin(pose.theta + w * dt) - math.sin(pose.theta))
        y = pose.y - v / w * (math.cos(pose.theta + w * dt) - math.cos(pose.theta))
    return Pose2D(x, y, pose.theta + w * dt), v, w


def footprint_hits(world: OccupancyMap, pose: Pose2D) -> bool:
    """Whether the P3-DX footprint (filled, sampled every 1 cm) overlaps an occupied cell."""
    xs = np.arange(-0.23, 0.2201, 0.01)
    ys = np.arange(-0.21, 0.2101, 0.01)
    gx, gy = np.meshgrid(xs, ys)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    wx = pose.x + c * gx - s * gy
    wy = pose.y + s * gx + c * gy
    ix, iy = world.world_to_cell(wx, wy)
    ok = world.in_bounds(ix, iy)
    return bool(np.any(world.data[iy[ok], ix[ok]] == 100))


def drive(nav: Navigator, world: OccupancyMap, start: Pose2D, goal: Pose2D,
          max_ticks: int = 1500, laser: bool = False) -> tuple[Pose2D, list[Pose2D], int]:
    """Closed loop at 10 Hz until the goal is no longer active; returns (final pose, poses,
    ticks)."""
    pose, v, w = start, 0.0, 0.0
    nav.set_goal(goal, start)
    poses = [pose]
    tick = 0
    for tick in range(max_ticks):
        scan = (raycast(world, pose), LASER_ANGLES, MOUNT) if laser else None
        cmd = nav.update(tick * 0.1, pose, v, w, scan)
        if nav.status != "active":
            break
        pose, v, w = unicycle(pose, v, w, cmd)
        poses.append(pose)
    return pose, poses, tick


assert len(P3DX_FOOTPRINT) == 4
