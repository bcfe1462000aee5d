"""Footprint collision against the world grid, and the rigid body that never tunnels.

Frames: poses in the world frame (m, rad); the footprint polygon (convex, base frame) comes
from :class:`RobotLimits`. Occupied cells (value 100) are obstacles; unknown and free cells
are not. Outside the grid counts as an obstacle by default (the robot cannot leave the map).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import ndimage

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.sim.kinematics import DiffDrive, RobotState, integrate_arc
from ocu_server.sim.limits import RobotLimits

FloatArray = npt.NDArray[np.float64]

CONTACT_MARGIN_M = 0.01
"""Footprint inflation (m) within which the robot counts as touching an obstacle."""

BROAD_SLACK_M = 1e-4
"""Distance (m) by which the two-disc broad phase must clear every occupied cell (see
``CollisionWorld._discs_clear``): large against rounding, small against a cell."""


class CollisionWorld:
    """Exact convex-footprint vs occupied-cell test with a distance-transform broad phase."""

    def __init__(self, world: OccupancyMap, limits: RobotLimits | None = None,
                 outside_is_obstacle: bool = True) -> None:
        self.world = world
        self.limits = limits if limits is not None else RobotLimits()
        self.outside_is_obstacle = outside_is_obstacle
        self._occ = world.occupied
        self._corners = self.limits.footprint_array()
        edges = np.roll(self._corners, -1, axis=0) - self._corners
        normals = np.stack((edges[:, 1], -edges[:, 0]), axis=1)
        normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        # parallel edges give the same separating axis: keep one normal per direction
        axes: list[FloatArray] = []
        for nrm in normals:
            if all(abs(float(nrm @ a)) < 1.0 - 1e-9 for a in axes):
                axes.append(nrm)
        # rows: unit axes in the base frame; x and y of the world are added per pose
        self._axes_body = np.array(axes)
        self._axes_world = np.zeros((2 + len(axes), 2))  # scratch: world x, y, rotated normals
        self._axes_world[0, 0] = self._axes_world[1, 1] = 1.0
        self._radius = self.limits.footprint_radius
        self.radius = self._radius
        """Circumscribed footprint radius (m), ``limits.footprint_radius`` computed once."""
        # the grid's placement, read on every test (the grid is static, as ``_dist`` is)
        self._bounds = world.bounds
        self._res = world.resolution
        self._ox, self._oy = world.origin_x, world.origin_y
        self._w, self._h = world.width, world.height
        self._broad_extra = math.sqrt(2.0) * world.resolution
        # a finer broad phase: two discs (centres in the base frame, radii, m) covering the
        # footprint's bounding box, split across its longer side
        (x0, y0), (x1, y1) = self._corners.min(axis=0), self._corners.max(axis=0)
        if x1 - x0 >= y1 - y0:
            halves = [(x0, y0, 0.5 * (x0 + x1), y1), (0.5 * (x0 + x1), y0, x1, y1)]
        else:
            halves = [(x0, y0, x1, 0.5 * (y0 + y1)), (x0, 0.5 * (y0 + y1), x1, y1)]
        self._discs = [(float(0.5 * (a + c)), float(0.5 * (b + d)),
                        float(0.5 * math.hypot(c - a, d - b))) for a, b, c, d in halves]
        # metres from each cell centre to the nearest occupied cell centre (inf if none)
        if self._occ.any():
            self._dist: FloatArray = ndimage.distance_transform_edt(~self._occ) * world.resolution
        else:
            self._dist = np.full(self._occ.shape, np.inf)

    def footprint_world(self, pose: Pose2D) -> FloatArray:
        """Footprint corners (N, 2) in the world frame (m)."""
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        out: FloatArray = self._corners @ np.array([[c, s], [-s, c]])
        out += (pose.x, pose.y)
        return out

    def clearance(self, pose: Pose2D) -> float:
        """Distance (m) from the base centre's cell centre to the nearest occupied cell centre."""
        ix = math.floor((pose.x - self._ox) / self._res)
        iy = math.floor((pose.y - self._oy) / self._res)
        if not (0 <= ix < self._w and 0 <= iy < self._h):
            return 0.0 if self.outside_is_obstacle else math.inf
        return float(self._dist[iy, ix])

    def _discs_clear(self, pose: Pose2D, margin: float) -> bool:
        """True if every occupied cell is farther than ``sqrt(2) * (margin + BROAD_SLACK_M)``
        from the footprint, by the two covering discs: for each, the EDT clearance of the cell
        holding its centre exceeds its radius + that distance + a cell diagonal (half a
        diagonal from the centre to its cell's centre, half from an occupied cell's centre to
        any point of it). Then, for every occupied cell, one of the narrow phase's axes
        separates the footprint from it by more than ``margin + BROAD_SLACK_M`` (the SAT axes
        include the square cell's, so consecutive axes are at most 90 degrees apart and the
        best one shows at least distance / sqrt 2), far beyond the narrow phase's rounding
        (~1e-14 m): it would return exactly 0, so this gives the same result, cheaper."""
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        extra = math.sqrt(2.0) * (margin + BROAD_SLACK_M) + self._broad_extra
        for bx, by, rho in self._discs:
            cx = pose.x + c * bx - s * by
            cy = pose.y + s * bx + c * by
            ix = math.floor((cx - self._ox) / self._res)
            iy = math.floor((cy - self._oy) / self._res)
            if not (0 <= ix < self._w and 0 <= iy < self._h):
                return False
            if not float(self._dist[iy, ix]) > rho + extra:
                return False
        return True

    def footprint_collides(self, pose: Pose2D, margin: float = 0.0) -> bool:
        """True if the footprint, grown by ``margin`` (m), overlaps an occupied cell.

        Broad phase: the EDT clearance at the centre exceeds the footprint radius plus margin
        plus a cell diagonal -> free. Narrow phase: separating-axis test of the polygon against
        every occupied cell in its bounding box (axes: x, y and the polygon edge normals;
        the margin widens the polygon's projection on each axis). Touching is not overlap.
        """
        return self.penetration(pose, margin) > 0.0

    def broad_clear(self, pose: Pose2D, margin: float = 0.0) -> bool:
        """The broad phases of :meth:`penetration`: True when they show the footprint grown by
        ``margin`` (m, >= 0) clear of every occupied cell and of the grid's edge (then the
        penetration is exactly 0). Monotone in ``margin``: clear at ``margin`` implies clear at
        every smaller margin (each bound only grows with it, and rounding is monotone)."""
        reach = self._radius + margin
        gx0, gy0, gx1, gy1 = self._bounds
        if (pose.x - reach < gx0 or pose.y - reach < gy0
                or pose.x + reach > gx1 or pose.y + reach > gy1):
            return False
        return self.clearance(pose) > reach + self._broad_extra or self._discs_clear(pose, margin)

    def penetration(self, pose: Pose2D, margin: float = 0.0) -> float:
        """How deep (m) the footprint (grown by ``margin``) overlaps obstacles; 0 when free.

        Sum over overlapped cells of the separating-axis overlap depth (the smallest
        translation along a tested axis that separates them), plus how far corners are off
        the grid when ``outside_is_obstacle``. Continuous in the pose, so it can tell whether a
        motion deepens an existing overlap.
        """
        if self.broad_clear(pose, margin):
            return 0.0
        m = self.world
        res = self._res
        gx0, gy0, gx1, gy1 = self._bounds
        poly = self.footprint_world(pose)
        xs, ys = poly[:, 0].tolist(), poly[:, 1].tolist()
        xmin, xmax = min(xs) - margin, max(xs) + margin
        ymin, ymax = min(ys) - margin, max(ys) + margin
        outside = 0.0
        if self.outside_is_obstacle:
            outside = (max(gx0 - xmin, 0.0) + max(xmax - gx1, 0.0)
                       + max(gy0 - ymin, 0.0) + max(ymax - gy1, 0.0))
        ix0 = max(math.floor((xmin - m.origin_x) / res), 0)
        iy0 = max(math.floor((ymin - m.origin_y) / res), 0)
        ix1 = min(math.floor((xmax - m.origin_x) / res) + 1, m.width)
        iy1 = min(math.floor((ymax - m.origin_y) / res) + 1, m.height)
        if ix0 >= ix1 or iy0 >= iy1:
            return outside
        rows, cols = np.nonzero(self._occ[iy0:iy1, ix0:ix1])
        if rows.size == 0:
            return outside
        centres = np.empty((rows.size, 2))
        centres[:, 0] = cols
        centres[:, 1] = rows
        centres *= res
        centres += (m.origin_x + (ix0 + 0.5) * res, m.origin_y + (iy0 + 0.5) * res)
        # separating axes (world frame): x, y, then the rotated polygon edge normals
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        axes = self._axes_world
        np.matmul(self._axes_body, np.array([[c, s], [-s, c]]), out=axes[2:])
        proj = poly @ axes.T  # (corners, axes)
        lo = proj.min(axis=0) - margin
        hi = proj.max(axis=0) + margin
        cp = centres @ axes.T  # (cells, axes)
        ext = (0.5 * res) * np.abs(axes).sum(axis=1)
        # overlap depth of each cell on each axis; <= 0 on any axis = separated (or touching)
        depth = np.minimum(cp + ext - lo, hi - (cp - ext)).min(axis=1)
        return outside + float(depth[depth > 0.0].sum())


@dataclass(frozen=True, slots=True)
class StepResult:
    """Outcome of one body step: new state, in contact this step, a new collision episode
    started this step, and whether the commanded motion was blocked (stopped short)."""

    state: RobotState
    contact: bool
    new_collision: bool
    blocked: bool = False


class Body:
    """The simulated robot body: drive + collision, counting collision episodes.

    A step integrates the drive; the motion is checked at sub-steps no longer than half a cell
    of footprint travel (so thin walls cannot be tunnelled), and a colliding motion is bisected
    (``bisect_iterations``) to the last free pose along the same arc, with v = w = 0. A body
    that already overlaps an obstacle may only make motions that reduce its penetration depth
    (so it can back out but not push further in).
    ``contact`` is True when blocked or within ``contact_margin`` m of an obstacle. An episode
    starts when contact begins and is counted once in ``collisions`` until the robot has been
    out of contact for at least ``cooldown_s`` seconds.
    """

    def __init__(self, world: CollisionWorld, drive: DiffDrive, state: RobotState,
                 cooldown_s: float = 0.5, contact_margin: float = CONTACT_MARGIN_M,
                 bisect_iterations: int = 8) -> None:
        if cooldown_s < 0.0 or contact_margin < 0.0 or bisect_iterations < 1:
            raise ValueError("cooldown_s, contact_margin must be >= 0; bisect_iterations >= 1")
        self.world = world
        self.drive = drive
        self.state = state
        self.cooldown_s = cooldown_s
        self.contact_margin = contact_margin
        self.bisect_iterations = bisect_iterations
        self.collisions = 0
        self.in_episode = False
        self.in_contact = False
        self._free_time = 0.0

    def step(self, cmd: Twist2D, dt: float) -> StepResult:
        """Advance ``dt`` s under command ``cmd``."""
        s0 = self.state
        v1, w1, va, wa = self.drive.ramp(s0, cmd, dt)
        cw = self.world
        # check the arc at sub-steps of <= half a cell of footprint travel (no tunnelling)
        travel = abs(va * dt) + abs(wa * dt) * cw.radius
        n_sub = max(1, math.ceil(travel / (0.5 * cw.world.resolution)))
        blocked = False
        new = RobotState(integrate_arc(s0.pose, va, wa, dt), v1, w1)
        # broad phase of the end pose at the contact margin: if clear, it neither collides nor
        # is in contact (``broad_clear`` is monotone in the margin), so both tests are skipped
        end_clear = cw.broad_clear(new.pose, self.contact_margin)
        for k in range(1, n_sub + 1):
            if k == n_sub and end_clear:
                break
            t_k = dt * k / n_sub
            pose_k = new.pose if k == n_sub else integrate_arc(s0.pose, va, wa, t_k)
            if cw.footprint_collides(pose_k):
                start_depth = cw.penetration(s0.pose) if k == 1 else 0.0
                if start_depth > 0.0:
                    # already overlapping (e.g. spawned or an obstacle appeared): allow only
                    # motions that do not deepen the overlap, so the robot can back out
                    if cw.penetration(new.pose) < start_depth:
                        break
                    final = s0.pose
                else:
                    final = self._last_free(s0.pose, va, wa, dt * (k - 1) / n_sub, t_k)
                blocked = True
                new = RobotState(final, 0.0, 0.0)
                break
        self.state = new
        contact = blocked or (not end_clear
                              and cw.footprint_collides(new.pose, self.contact_margin))
        new_collision = False
        if contact:
            self._free_time = 0.0
            if not self.in_episode:
                self.in_episode = True
                self.collisions += 1
                new_collision = True
        else:
            self._free_time += dt
            if self.in_episode and self._free_time >= self.cooldown_s - 1e-12:
                self.in_episode = False
        self.in_contact = contact
        return StepResult(new, contact, new_collision, blocked)

    def _last_free(self, start: Pose2D, va: float, wa: float, t_free: float,
                   t_hit: float) -> Pose2D:
        """Bisect the arc between times t_free (free) and t_hit (colliding): last free pose."""
        lo, hi = t_free, t_hit
        for _ in range(self.bisect_iterations):
            mid = 0.5 * (lo + hi)
            if self.world.footprint_collides(integrate_arc(start, va, wa, mid)):
                hi = mid
            else:
                lo = mid
        return integrate_arc(start, va, wa, lo) if lo > 0.0 else start
