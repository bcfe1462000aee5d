"""base_local_planner's TrajectoryPlanner with ``dwa: true`` (the 2017 experiment's local planner).

Per control tick, from the robot's pose (world, m/rad) and current velocity (m/s, rad/s):

- dynamic window with dt = 1/controller_frequency: ``v in [max(min_vel_x, v - a dt),
  max(min(max_vel_x, d_goal/sim_time, v + a dt), min_vel_x)]``, ``w in [max(-max_w, w - a_w dt),
  min(max_w, w + a_w dt)]``; ``d_goal`` is the distance to the last path point inside the local
  window (the end of base_local_planner's transformed plan, i.e. the goal once it is in view);
- candidates: for each of ``vx_samples`` speeds, w = 0 and ``vtheta_samples - 1`` turn rates
  (as the original loop: min, min + dw, ..., max - dw); rotations in place at the
  ``vtheta_samples`` rates limited to ``|w| >= min_in_place_vel_theta``; an escape reverse at
  ``escape_vel`` when nothing else is valid, then "escape" mode (forward candidates skipped)
  until the robot has moved 0.1 m or turned 45 deg. base_local_planner backs up even if the
  reverse footprint hits something; that is ``escape_through_obstacles`` (default off: a
  blocked reverse gives no valid command and ends escape mode);
- each candidate is rolled out at constant velocity over ``sim_time`` (closed-form arcs) at the
  original step count ``int(max(|v| sim_time / sim_granularity, |w| / angular_sim_granularity)
  + 0.5)``, the points being t = 0, dt, ..., (n - 1) dt as in the original; all candidates are
  evaluated at once in numpy;
- cost = pdist_scale * path_dist + gdist_scale * goal_dist + occdist_scale * occ_cost, with
  path_dist / goal_dist (cells) taken at the last point: the 4-connected (Manhattan) distance to
  the nearest global-path cell / to the local goal cell (closed form, walking to the path then
  along it, where the original runs a breadth-first search through the window's free cells),
  occ_cost = the highest costmap cost under the centre or the footprint outline;
- a point is a collision if the centre cell is inscribed/lethal/unknown, any footprint outline
  cell is lethal/unknown, or a footprint point leaves the window; the current pose (t = 0) is
  not checked (deviation: the original's check there can deadlock a robot in contact). The
  outline is checked cell by cell only where an obstacle is within the circumscribed radius
  (elsewhere it cannot hit).
- rotations replace the best forward trajectory when their cost is not higher; among them the
  one whose ``heading_lookahead`` point is closest to the local goal wins, with the original's
  anti-oscillation flags (after two ticks turning one way, the other way is barred until the
  robot has moved ``oscillation_reset_dist``).

Goal handling (TrajectoryPlannerROS): within ``xy_goal_tolerance`` of the final goal (latched if
``latch_xy_goal_tolerance``) the robot first stops with the acceleration limits, then rotates in
place to the goal heading; the goal is reached when the heading is within ``yaw_goal_tolerance``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.nav import kernels
from ocu_server.nav.costmap import (
    INSCRIBED,
    LETHAL,
    NO_INFORMATION,
    P3DX_FOOTPRINT,
    Costmap,
    WindowSource,
    cost_of_distance,
)
from ocu_server.nav.costmap import circumscribed_radius as _circ
from ocu_server.nav.costmap import inscribed_radius as _ins

F64Array = npt.NDArray[np.float64]
F32Array = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.intp]

COLLISION = -1.0
UNREACHABLE = -2.0


class DwaConfig(BaseModel):
    """TrajectoryPlannerROS parameters (defaults: the 2017 experiment, the rest ROS defaults)."""

    model_config = ConfigDict(extra="forbid")

    max_vel_x: float = Field(0.4, gt=0.0, le=2.0, description="m/s")
    min_vel_x: float = Field(0.1, ge=0.0, le=2.0, description="m/s")
    max_vel_theta: float = Field(0.8, gt=0.0, le=5.0, description="rad/s")
    min_vel_theta: float = Field(-0.8, ge=-5.0, lt=0.0, description="rad/s")
    min_in_place_vel_theta: float = Field(0.4, ge=0.0, le=5.0, description="rad/s")
    acc_lim_x: float = Field(0.5, gt=0.0, le=10.0, description="m/s^2")
    acc_lim_theta: float = Field(2.0, gt=0.0, le=20.0, description="rad/s^2")
    sim_time: float = Field(1.5, gt=0.0, le=10.0, description="s")
    sim_granularity: float = Field(0.025, gt=0.0, le=1.0, description="m")
    angular_sim_granularity: float = Field(0.025, gt=0.0, le=1.0, description="rad")
    vx_samples: int = Field(13, ge=2, le=100)
    vtheta_samples: int = Field(20, ge=2, le=200)
    pdist_scale: float = Field(0.72, ge=0.0)
    gdist_scale: float = Field(0.68, ge=0.0)
    occdist_scale: float = Field(0.02, ge=0.0)
    heading_lookahead: float = Field(0.325, ge=0.0, le=5.0, description="m")
    escape_vel: float = Field(-0.1, le=0.0, ge=-2.0, description="m/s")
    escape_through_obstacles: bool = Field(
        False, description="original behaviour: back up at escape_vel even if that collides")
    escape_reset_dist: float = Field(0.10, ge=0.0, description="m")
    escape_reset_theta: float = Field(math.pi / 4.0, ge=0.0, description="rad")
    oscillation_reset_dist: float = Field(0.05, ge=0.0, description="m")
    controller_frequency: float = Field(10.0, gt=0.0, le=100.0, description="Hz")
    xy_goal_tolerance: float = Field(0.2, gt=0.0, description="m")
    yaw_goal_tolerance: float = Field(0.09, gt=0.0, description="rad")
    latch_xy_goal_tolerance: bool = Field(True, description="once in xy tolerance, only rotate")
    trans_stopped_velocity: float = Field(0.01, ge=0.0, description="m/s")
    rot_stopped_velocity: float = Field(0.01, ge=0.0, description="rad/s")
    prune_distance: float = Field(1.0, ge=0.0, description="drop path points behind until "
                                  "one is within this distance (m), like prune_plan")
    window_size: float = Field(4.0, gt=0.5, le=20.0, description="local window side (m)")
    footprint: tuple[tuple[float, float], ...] = Field(P3DX_FOOTPRINT, min_length=3)
    holonomic_robot: Literal[False] = False
    dwa: Literal[True] = True


@dataclass
class DwaDebug:
    """What the planner did this tick (for logs / the UI)."""

    state: str = "idle"
    """moving | escape | stopping | rotating_to_goal | reached | no_path | no_valid"""
    window: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    """(v_min, v_max, w_min, w_max) of the dynamic window (m/s, rad/s)."""
    n_candidates: int = 0
    n_valid: int = 0
    """Valid candidates among those costed (not counting the escape reverse)."""
    n_pruned: int = 0
    """Forward candidates not costed: they could not be the cheapest (branch and bound)."""
    best_cost: float = -1.0
    local_goal: tuple[float, float] | None = None
    best_trajectory: F64Array | None = None
    """(K, 3) x, y, theta of the chosen rollout (world frame)."""
    reason: str = ""


@dataclass
class _Rollouts:
    cost: F64Array
    x_end: F64Array
    y_end: F64Array
    th_end: F64Array
    pose: Pose2D = field(repr=False)
    vs: F64Array = field(repr=False)
    ws: F64Array = field(repr=False)
    n: IntArray = field(repr=False)
    kmax: int = field(repr=False)
    sim_time: float = field(repr=False)

    def trajectory(self, i: int) -> F64Array:
        """(kmax, 3) x, y, theta of rollout ``i`` (world frame; a short rollout repeats its
        last point), computed as the compiled scoring computes its points."""
        return kernels.rollout_trajectory(float(self.vs[i]), float(self.ws[i]), int(self.n[i]),
                                          self.kmax, self.sim_time, self.pose.x, self.pose.y,
                                          self.pose.theta)


@dataclass
class _Plan:
    """What :meth:`DwaPlanner.compute` needs of a planning pass (see :func:`kernels.dwa_plan`)."""

    status: int
    """0 = no path point in the window, 1 = none of its cells in it, 2 = scored."""
    best: int = -1
    n_candidates: int = 0
    n_valid: int = 0
    n_pruned: int = 0
    best_v: float = 0.0
    best_w: float = 0.0
    best_cost: float = -1.0
    escape_cost: float = -1.0
    escape_v: float = 0.0
    n_best: int = 1
    """Step count of the chosen rollout (of the escape reverse when nothing is valid)."""
    kmax: int = 1
    local_goal: tuple[float, float] | None = None
    window: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def _outline(footprint: tuple[tuple[float, float], ...], spacing: float) -> F64Array:
    """Points (P, 2) along the closed footprint polygon, at most ``spacing`` (m) apart."""
    pts = np.asarray(footprint, dtype=np.float64)
    out = []
    for a, b in zip(pts, np.roll(pts, -1, axis=0), strict=True):
        n = max(1, math.ceil(float(np.hypot(*(b - a))) / spacing))
        s = np.arange(n)[:, None] / n
        out.append(a + s * (b - a))
    return np.concatenate(out)


class DwaPlanner:
    """Stateful local planner (escape and oscillation flags, xy-goal latch), like ROS's."""

    def __init__(self, config: DwaConfig | None = None) -> None:
        self.config = config or DwaConfig()
        self._fine: F64Array | None = None
        self._fine_res = 0.0
        self._coarse_step = 0.1
        self._coarse = _outline(self.config.footprint, self._coarse_step)
        self._tables_key: tuple[float, float, float, float] | None = None
        self._tables_val: tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8], F32Array,
                                F32Array, F32Array, F32Array] | None = None
        self.r_circ = _circ(self.config.footprint)
        self.r_ins = _ins(self.config.footprint)
        self.inflation_radius = 0.55
        self.cost_scaling_factor = 10.0
        """Inflation parameters used to cost footprint points (set by the Navigator)."""
        self.fused = True
        """Plan with :func:`kernels.dwa_plan` where the costmap allows (False: the reference
        Python code, :meth:`_plan_reference`; the same results)."""
        self._par_key: tuple[float, ...] | None = None
        self._par: F64Array = np.zeros(0)
        self.reset()

    def reset_escape(self) -> None:
        """Leave escape mode and forget the anti-oscillation flags (after a recovery)."""
        self.escaping = False
        self.rotating_left = self.rotating_right = False
        self.stuck_left = self.stuck_right = False

    def reset(self) -> None:
        """Forget the per-goal state (call on a new goal)."""
        self.xy_latched = False
        self.rotating_to_goal = False
        self.escaping = False
        self.escape_pose = (0.0, 0.0, 0.0)
        self.prev_xy = (0.0, 0.0)
        self.rotating_left = self.rotating_right = False
        self.stuck_left = self.stuck_right = False

    # -- trajectory evaluation ----------------------------------------------------------
    def _evaluate(self, pose: Pose2D, vs: F64Array, ws: F64Array, cm: Costmap,
                  path_cells: IntArray, remaining: F64Array, n_prunable: int = 0
                  ) -> _Rollouts:
        """Roll out and score every (v, w) candidate; cost < 0 = invalid. Of the first
        ``n_prunable`` candidates only the cheapest valid one (first on ties) and its cost
        are wanted: the compiled scoring may leave the others that cannot be it uncosted
        (cost ``inf``; see :func:`kernels.score_rollouts`)."""
        cfg = self.config
        res = cm.resolution
        if self._fine is None or self._fine_res != res:
            self._fine = _outline(cfg.footprint, res)
            self._fine_res = res
        fine_outline = self._fine
        if cm.sq_distance is not None and cm.distance is not None:
            return self._score_compiled(pose, vs, ws, cm, path_cells, remaining, n_prunable)
        n = np.maximum((np.maximum(np.abs(vs) * cfg.sim_time / cfg.sim_granularity,
                                   np.abs(ws) / cfg.angular_sim_granularity) + 0.5
                        ).astype(np.intp), 1)
        kmax = int(n.max())
        # The distinct points only: step k of row r for k < n[r] (the 2-D layout pads short
        # rows with their last point), and the current pose (k = 0) once, as row 0's.
        nr = vs.size
        counts = n - 1
        counts[0] = n[0]
        row = np.repeat(np.arange(nr), counts)
        starts = np.cumsum(counts) - counts
        kk = np.arange(row.size) - starts[row]
        kk[counts[0]:] += 1
        w_row = ws[row]
        t = kk * (cfg.sim_time / n)[row]
        th = pose.theta + w_row * t
        sin_th, cos_th = np.sin(th), np.cos(th)
        straight = np.abs(ws) < 1e-9
        w_safe = np.where(straight, 1.0, ws)
        vw = (vs / w_safe)[row]
        xs = pose.x + vw * (sin_th - math.sin(pose.theta))
        ys = pose.y - vw * (cos_th - math.cos(pose.theta))
        if straight.any():  # w = 0 rows: straight lines
            sp = np.nonzero(straight[row])[0]
            vt = vs[row[sp]] * t[sp]
            xs[sp] = pose.x + vt * math.cos(pose.theta)
            ys[sp] = pose.y + vt * math.sin(pose.theta)
        ix = np.floor((xs - cm.origin_x) / res).astype(np.intp)
        iy = np.floor((ys - cm.origin_y) / res).astype(np.intp)
        inside = (ix >= 0) & (ix < cm.width) & (iy >= 0) & (iy < cm.height)
        all_inside = bool(inside.all())
        flat = iy * cm.width + ix
        if not all_inside:
            flat[~inside] = 0
        c = cm.data.ravel().take(flat).astype(np.float64)
        dist = (cm.distance.ravel().take(flat).astype(np.float64) if cm.distance is not None
                else np.zeros_like(c))
        if not all_inside:
            c[~inside] = NO_INFORMATION
            dist[~inside] = 0.0
        hit = c >= INSCRIBED
        # Footprint outline. Away from obstacles (centre farther than the circumscribed radius)
        # it cannot hit anything and its highest cost is taken as the cost at the centre's
        # obstacle distance minus the inscribed radius (exact for a wall along a side). Closer,
        # the outline is sampled every ``_coarse_step`` m on the obstacle-distance field; where
        # a sample comes within half a step (+ half a cell diagonal) of an obstacle, the outline
        # is checked cell by cell (lethal or unknown = collision), as the original does.
        occ = np.maximum(c, cost_of_distance(dist - self.r_ins, self.r_ins,
                                             self.inflation_radius, self.cost_scaling_factor))
        half_diag = 0.5 * math.sqrt(2.0) * res
        band = ~hit & (dist < self.r_circ + half_diag)
        if cm.distance is not None and band.any():
            bx, by = xs[band], ys[band]
            bc = cos_th[band].astype(np.float32)
            bs = sin_th[band].astype(np.float32)
            dmin = self._outline_min(cm.distance, cm, bx, by, bc, bs, self._coarse
                                     ).astype(np.float64)
            occ_b = np.maximum(occ[band], cost_of_distance(
                dmin, self.r_ins, self.inflation_radius, self.cost_scaling_factor))
            unsure = dmin <= 0.5 * self._coarse_step + half_diag
            if unsure.any():
                fine = self._outline_cells(cm, bx[unsure], by[unsure], bc[unsure], bs[unsure],
                                           fine_outline)
                sub = np.zeros(bx.shape, dtype=np.bool_)
                sub[unsure] = (fine >= LETHAL).any(axis=1)  # lethal (254) or unknown (255)
                hit[band] = sub
                occ_b[unsure] = np.maximum(occ_b[unsure], fine.max(axis=1))
            occ[band] = occ_b
        # The first point is the robot's current pose: the original rejects every candidate
        # when that footprint already touches an obstacle cell (contact, or a noisy mark next
        # to the robot), which leaves only the blind escape reverse and can deadlock against a
        # wall; here only the motion is checked, so the robot can drive out of contact.
        if kmax > 1:
            hit[0] = False
        # Row-wise: any collision, highest cost (the shared first point counts for every row).
        if bool(counts.all()):  # rows are contiguous runs of points
            collided = np.logical_or.reduceat(hit, starts) | hit[0]
            occ_cost = np.maximum(np.maximum.reduceat(occ, starts), occ[0])
        else:  # a row with n = 1 has only the shared point
            hit_rows = np.zeros((nr, kmax), dtype=np.bool_)
            occ_rows = np.zeros((nr, kmax))
            hit_rows[row, kk] = hit
            occ_rows[row, kk] = occ
            hit_rows[:, 0] = hit[0]
            occ_rows[:, 0] = occ[0]
            collided = hit_rows.any(axis=1)
            occ_cost = occ_rows.max(axis=1)
        last = np.cumsum(counts) - 1  # each row's last point (row 0's first point if n = 1)
        last[counts == 0] = 0
        pdist, gdist = self._distances(ix[last], iy[last], path_cells, remaining)
        cost = cfg.pdist_scale * pdist + cfg.gdist_scale * gdist + cfg.occdist_scale * occ_cost
        cost = np.where(collided, COLLISION, cost)
        return _Rollouts(cost, xs[last], ys[last], th[last], pose, vs, ws, n, kmax,
                         cfg.sim_time)

    def _score_compiled(self, pose: Pose2D, vs: F64Array, ws: F64Array, cm: Costmap,
                        path_cells: IntArray, remaining: F64Array, n_prunable: int = 0
                        ) -> _Rollouts:
        """:meth:`_evaluate` in one compiled pass (:func:`kernels.score_rollouts`), for a
        costmap that carries its squared cell distances: the costs of distances come from
        tables over the squared distances (built with the same formula on the same float32
        distances); the headings' sin/cos come from a rotation recurrence (within 1e-14 of
        numpy's, see the kernel)."""
        cfg = self.config
        assert cm.sq_distance is not None and cm.distance is not None
        res = cm.resolution
        tables = self._tables(res)
        half_diag = 0.5 * math.sqrt(2.0) * res
        cost, x_end, y_end, th_end, n = kernels.score_rollouts(
            vs, ws, cfg.sim_time, cfg.sim_granularity, cfg.angular_sim_granularity, pose.x,
            pose.y, pose.theta, cm.data, cm.distance, cm.sq_distance, cm.origin_x,
            cm.origin_y, res, tables[0], tables[1], tables[2], tables[3], tables[4],
            tables[5], self.r_circ + half_diag, 0.5 * self._coarse_step + half_diag,
            np.ascontiguousarray(path_cells[:, 0]), np.ascontiguousarray(path_cells[:, 1]),
            remaining, cfg.pdist_scale, cfg.gdist_scale, cfg.occdist_scale, n_prunable, 0, 0,
            -1, -1)
        return _Rollouts(cost, x_end, y_end, th_end, pose, vs, ws, n, int(n.max()),
                         cfg.sim_time)

    def _tables(self, res: float) -> tuple[npt.NDArray[np.uint8], npt.NDArray[np.uint8],
                                           F32Array, F32Array, F32Array, F32Array]:
        """(centre cost, outline cost) per squared cell distance, and the coarse and fine
        outline points in cell units (float32), for cells of ``res`` (m); cached."""
        key = (res, self.r_ins, self.inflation_radius, self.cost_scaling_factor)
        if self._tables_key != key or self._tables_val is None:
            m = math.ceil((self.inflation_radius + self.r_ins) / res) + 3
            sq = np.arange(m * m + 1, dtype=np.float32)
            # exactly the distances the costmap holds: sqrt(float32(sq)) * float32(res)
            d = (np.sqrt(sq) * np.float32(res)).astype(np.float64)
            centre = cost_of_distance(d - self.r_ins, self.r_ins, self.inflation_radius,
                                      self.cost_scaling_factor)
            outline = cost_of_distance(d, self.r_ins, self.inflation_radius,
                                       self.cost_scaling_factor)
            # every larger squared distance (also SQ_FAR = inf) costs what the last entry does
            assert centre[-1] == 0 and outline[-1] == 0
            inv = 1.0 / res
            fine = _outline(self.config.footprint, res)
            f32 = np.float32
            self._tables_val = (
                centre, outline, (self._coarse[:, 0] * inv).astype(f32),
                (self._coarse[:, 1] * inv).astype(f32), (fine[:, 0] * inv).astype(f32),
                (fine[:, 1] * inv).astype(f32))
            self._tables_key = key
        return self._tables_val

    @staticmethod
    def _outline_flat(cm: Costmap, x: F64Array, y: F64Array, cs: F32Array, sn: F32Array,
                      outline: F64Array) -> tuple[IntArray, npt.NDArray[np.bool_] | None]:
        """Flat cell indices (poses, points) of the outline of poses (x, y, heading cos/sin)
        and the in-grid mask (None if all are inside; outside points index cell 0)."""
        # In cell units: (x - origin) / res per pose, the outline / res per point.
        # float32 (deliberately): window cell coordinates are < 1000, so the rounding error is
        # ~1e-4 cell, and the (poses x points) products run at twice the float64 speed.
        inv = 1.0 / cm.resolution
        f32 = np.float32
        gx = ((x - cm.origin_x) * inv).astype(f32)[:, None]
        gy = ((y - cm.origin_y) * inv).astype(f32)[:, None]
        cs, sn = cs[:, None], sn[:, None]
        ox = (outline[None, :, 0] * inv).astype(f32)
        oy = (outline[None, :, 1] * inv).astype(f32)
        jx = np.floor(gx + (cs * ox - sn * oy)).astype(np.int32)
        jy = np.floor(gy + (sn * ox + cs * oy)).astype(np.int32)
        flat = (jy * np.int32(cm.width) + jx).astype(np.intp)
        # Every outline point is within the outline's radius of its pose: skip the per-point
        # bounds test when all poses are that far inside the grid.
        r = float(np.max(np.abs(outline))) * math.sqrt(2.0) * inv + 1e-6  # >= the radius
        if gx.size and (float(gx.min()) - r >= 0.0 and float(gx.max()) + r < cm.width
                        and float(gy.min()) - r >= 0.0 and float(gy.max()) + r < cm.height):
            return flat, None
        ok = (jx >= 0) & (jx < cm.width) & (jy >= 0) & (jy < cm.height)
        if bool(ok.all()):
            return flat, None
        flat[~ok] = 0
        return flat, ok

    def _outline_min(self, field: npt.NDArray[np.float32], cm: Costmap, x: F64Array,
                     y: F64Array, cs: F32Array, sn: F32Array, outline: F64Array
                     ) -> npt.NDArray[np.float32]:
        """Smallest ``field`` value under the outline points of each pose (0 off the grid)."""
        flat, ok = self._outline_flat(cm, x, y, cs, sn, outline)
        vals = field.ravel().take(flat)
        if ok is not None:
            vals[~ok] = 0.0
        out: npt.NDArray[np.float32] = vals.min(axis=1)
        return out

    def _outline_cells(self, cm: Costmap, x: F64Array, y: F64Array, cs: F32Array,
                       sn: F32Array, outline: F64Array) -> npt.NDArray[np.uint8]:
        """Costs (poses, points) under the outline (255 off the grid)."""
        flat, ok = self._outline_flat(cm, x, y, cs, sn, outline)
        vals: npt.NDArray[np.uint8] = cm.data.ravel().take(flat)
        if ok is not None:
            vals[~ok] = NO_INFORMATION
        return vals

    @staticmethod
    def _distances(ex: IntArray, ey: IntArray, path_cells: IntArray, remaining: F64Array
                   ) -> tuple[F64Array, F64Array]:
        """(path_dist, goal_dist) in cells of window cells (ex, ey).

        path_dist = 4-connected distance to the nearest path cell; goal_dist = path_dist plus
        the 4-connected length of the path from that nearest path cell to the local goal (the
        one nearest the goal on ties). The original computes both by breadth-first search
        through the window's free cells; going via the (obstacle-free) global path gives the
        same values near the path without a search, and never measures through a wall.
        """
        # ``remaining`` strictly decreases along the path, so the smallest remaining length
        # among the nearest path cells is that of the last one. Path cells that cannot be
        # nearest to any query cell are skipped (farther, Manhattan, from the queries' bounding
        # box than some path cell is from its farthest corner): every nearest cell (and so
        # every tie) survives, so the result is unchanged. Compiled: ~300 x 300 small integer
        # operations per call, too many for numpy's per-call overhead to pay off.
        if path_cells.shape[0] == 0:
            raise ValueError("no path cells to measure the distance to")
        pd, gd = kernels.path_distances(
            np.ascontiguousarray(ex, dtype=np.intp), np.ascontiguousarray(ey, dtype=np.intp),
            np.ascontiguousarray(path_cells[:, 0], dtype=np.intp),
            np.ascontiguousarray(path_cells[:, 1], dtype=np.intp),
            np.ascontiguousarray(remaining, dtype=np.float64))
        return pd, gd

    # -- path handling ------------------------------------------------------------------
    def local_path(self, pose: Pose2D, path: F64Array) -> F64Array:
        """The part of ``path`` (N, 2, m) base_local_planner would use: pruned behind the
        robot, then the points from the first one within half the window while they stay
        within half the window of the robot."""
        if path.shape[0] == 0:
            return path
        if self.fused and path.dtype == np.float64 and path.ndim == 2 \
                and path.shape[1] == 2 and path.flags.c_contiguous:
            a, b = kernels.local_path_span(path, pose.x, pose.y,
                                           self.config.prune_distance ** 2,
                                           (self.config.window_size / 2.0) ** 2)
            return path[a:b]
        d2 = (path[:, 0] - pose.x) ** 2 + (path[:, 1] - pose.y) ** 2
        close = np.nonzero(d2 < self.config.prune_distance ** 2)[0]
        start = int(close[0]) if close.size else 0
        thr = (self.config.window_size / 2.0) ** 2
        within = d2[start:] <= thr
        if not within.any():
            return path[:0]
        i0 = int(np.argmax(within))
        out_after = np.nonzero(~within[i0:])[0]
        i1 = i0 + (int(out_after[0]) if out_after.size else within.size - i0)
        return path[start + i0:start + i1]

    @staticmethod
    def _path_cells(pts: F64Array, cm: Costmap) -> tuple[IntArray, F64Array]:
        """Ordered window cells (P, 2) (ix, iy) along the polyline (densified to res / 2) and
        the 4-connected path length (cells) from each to the last one (the local goal)."""
        px, py = pts[:, 0], pts[:, 1]
        if pts.shape[0] > 1:
            s = np.empty(px.size)
            s[0] = 0.0
            np.cumsum(np.hypot(np.diff(px), np.diff(py)), out=s[1:])
            # np.interp at np.append(np.arange(0, s[-1], res / 2), s[-1]), compiled
            px, py = kernels.densify(s, np.ascontiguousarray(px), np.ascontiguousarray(py),
                                     cm.resolution / 2.0)
        # cells inside the window, consecutive repeats dropped, remaining lengths: compiled
        cells, remaining = kernels.path_cells(
            np.ascontiguousarray(px, dtype=np.float64), np.ascontiguousarray(py, dtype=np.float64),
            cm.origin_x, cm.origin_y, cm.resolution, cm.width, cm.height)
        return cells, remaining

    # -- the planner --------------------------------------------------------------------
    def _window(self, v: float, w: float, d_goal: float) -> tuple[float, float, float, float]:
        cfg = self.config
        dt = 1.0 / cfg.controller_frequency
        v_max = max(min(cfg.max_vel_x, d_goal / cfg.sim_time, v + cfg.acc_lim_x * dt),
                    cfg.min_vel_x)
        v_min = max(cfg.min_vel_x, v - cfg.acc_lim_x * dt)
        w_max = min(cfg.max_vel_theta, w + cfg.acc_lim_theta * dt)
        w_min = max(cfg.min_vel_theta, w - cfg.acc_lim_theta * dt)
        return v_min, v_max, w_min, w_max

    def check(self, pose: Pose2D, v: float, w: float, path: F64Array, costmap: Costmap) -> bool:
        """Whether constant (v, w) from ``pose`` is collision-free over ``sim_time``."""
        cm = costmap.window(pose.x, pose.y, self.config.window_size)
        cells = np.zeros((1, 2), dtype=np.intp)
        r = self._evaluate(pose, np.array([v]), np.array([w]), cm, cells, np.zeros(1))
        return bool(r.cost[0] >= 0.0)

    def compute(self, pose: Pose2D, v: float, w: float, path: F64Array, costmap: Costmap,
                goal_theta: float | None = None) -> tuple[Twist2D, bool, DwaDebug]:
        """One control tick: (command, valid, debug). ``path`` (N, 2) world frame (m), its last
        point is the final goal; ``goal_theta`` (rad) the goal heading (None = any)."""
        cfg = self.config
        dbg = DwaDebug()
        if path.shape[0] == 0:
            dbg.state, dbg.reason = "no_path", "empty path"
            return Twist2D(), False, dbg
        gx, gy = float(path[-1, 0]), float(path[-1, 1])
        dt = 1.0 / cfg.controller_frequency
        if self.xy_latched or math.hypot(gx - pose.x, gy - pose.y) <= cfg.xy_goal_tolerance:
            cm = costmap.window(pose.x, pose.y, cfg.window_size)
            if cfg.latch_xy_goal_tolerance:
                self.xy_latched = True
            dyaw = 0.0 if goal_theta is None else wrap_angle(goal_theta - pose.theta)
            if abs(dyaw) <= cfg.yaw_goal_tolerance:
                self.rotating_to_goal = False
                self.xy_latched = False
                dbg.state = "reached"
                return Twist2D(), True, dbg
            stopped = (abs(v) <= cfg.trans_stopped_velocity
                       and abs(w) <= cfg.rot_stopped_velocity)
            if not self.rotating_to_goal and not stopped:
                v_stop = math.copysign(max(0.0, abs(v) - cfg.acc_lim_x * dt), v)
                w_stop = math.copysign(max(0.0, abs(w) - cfg.acc_lim_theta * dt), w)
                dbg.state = "stopping"
                if self.check(pose, v_stop, w_stop, path, cm):
                    return Twist2D(v_stop, w_stop), True, dbg
                dbg.reason = "cannot stop safely"
                return Twist2D(), False, dbg
            self.rotating_to_goal = True
            dbg.state = "rotating_to_goal"
            wt = self._rotate_to_goal(dyaw, w)
            if self.check(pose, 0.0, wt, path, cm):
                return Twist2D(0.0, wt), True, dbg
            dbg.reason = "rotation in place collides"
            return Twist2D(), False, dbg

        src = costmap.window_source(pose.x, pose.y, cfg.window_size) if self.fused else None
        plan = (self._plan_fused(pose, v, w, path, src) if src is not None
                else self._plan_reference(pose, v, w, path, costmap))
        if plan.status < 2:
            dbg.state, dbg.reason = "no_path", "no path point inside the local window"
            return Twist2D(), False, dbg
        dbg.local_goal = plan.local_goal
        dbg.window = plan.window
        dbg.n_candidates = plan.n_candidates
        dbg.n_pruned = plan.n_pruned
        dbg.n_valid = plan.n_valid
        x, y = pose.x, pose.y
        if plan.best >= 0:
            bv, bw = plan.best_v, plan.best_w
            if not bv > 0.0:
                if bw < 0.0:
                    if self.rotating_right:
                        self.stuck_right = True
                    self.rotating_right = True
                elif bw > 0.0:
                    if self.rotating_left:
                        self.stuck_left = True
                    self.rotating_left = True
                self.prev_xy = (x, y)
            self._reset_flags(pose)
            dbg.state = "moving"
            dbg.best_cost = plan.best_cost
            dbg.best_trajectory = kernels.rollout_trajectory(
                bv, bw, plan.n_best, plan.kmax, cfg.sim_time, x, y, pose.theta)
            return Twist2D(bv, bw), True, dbg

        # Nothing valid: back up slowly. The original does so even if the reverse footprint
        # hits something; by default here a blocked reverse is no command (and ends the escape
        # mode, which could otherwise never end: the robot cannot move the 0.1 m that resets it).
        ecost = plan.escape_cost
        if ecost == COLLISION and not cfg.escape_through_obstacles:
            self.escaping = False
            dbg.state, dbg.reason = "no_valid", "no valid trajectory (escape blocked)"
            return Twist2D(), False, dbg
        if not self.escaping and ecost > UNREACHABLE:
            self.escape_pose = (x, y, pose.theta)
            self.escaping = True
        self._reset_flags(pose)
        if ecost == COLLISION:
            ecost = 1.0
        dbg.best_cost = ecost
        if ecost < 0.0:
            dbg.state, dbg.reason = "no_valid", "no valid trajectory"
            return Twist2D(), False, dbg
        dbg.state = "escape"
        dbg.best_trajectory = kernels.rollout_trajectory(
            plan.escape_v, 0.0, plan.n_best, plan.kmax, cfg.sim_time, x, y, pose.theta)
        return Twist2D(plan.escape_v, 0.0), True, dbg

    def _fused_params(self, res: float) -> F64Array:
        """The scalar parameters of :func:`kernels.dwa_plan` (see there), cached per value."""
        cfg = self.config
        half_diag = 0.5 * math.sqrt(2.0) * res
        key = (res, self.r_circ, self._coarse_step, cfg.sim_time, cfg.sim_granularity,
               cfg.angular_sim_granularity, cfg.pdist_scale, cfg.gdist_scale,
               cfg.occdist_scale, cfg.controller_frequency, cfg.max_vel_x, cfg.min_vel_x,
               cfg.acc_lim_x, cfg.max_vel_theta, cfg.min_vel_theta, cfg.acc_lim_theta,
               cfg.min_in_place_vel_theta, cfg.escape_vel, cfg.heading_lookahead)
        if self._par_key != key:
            self._par = np.array([
                cfg.sim_time, cfg.sim_granularity, cfg.angular_sim_granularity,
                self.r_circ + half_diag, 0.5 * self._coarse_step + half_diag, cfg.pdist_scale,
                cfg.gdist_scale, cfg.occdist_scale, 1.0 / cfg.controller_frequency,
                cfg.max_vel_x, cfg.min_vel_x, cfg.acc_lim_x, cfg.max_vel_theta,
                cfg.min_vel_theta, cfg.acc_lim_theta, cfg.min_in_place_vel_theta,
                cfg.escape_vel, cfg.heading_lookahead], dtype=np.float64)
            self._par_key = key
        return self._par

    def _plan_fused(self, pose: Pose2D, v: float, w: float, path: F64Array,
                    src: WindowSource) -> _Plan:
        """The forward part of :meth:`compute` in one compiled call (:func:`kernels.dwa_plan`:
        the same values as :meth:`_plan_reference`, tested), on the window ``src`` of a
        costmap with squared distances (no copy of a static map's window)."""
        cfg = self.config
        res = src.resolution
        t = self._tables(res)
        p = path if path.flags.c_contiguous and path.dtype == np.float64 \
            else np.ascontiguousarray(path, dtype=np.float64)
        (status, best, nc, n_valid, n_pruned, n_best, kmax, bv, bw, bc, ec, lgx, lgy, v_min,
         v_max, w_min, w_max, _nf, _e) = kernels.dwa_plan(
            p, pose.x, pose.y, pose.theta, v, w, cfg.prune_distance ** 2,
            (cfg.window_size / 2.0) ** 2, src.data, src.distance, src.sq_distance, src.off_x,
            src.off_y, src.width, src.height, src.origin_x, src.origin_y, res,
            self._fused_params(res), cfg.vx_samples, cfg.vtheta_samples, not self.escaping,
            self.stuck_left, self.stuck_right, t[0], t[1], t[2], t[3], t[4], t[5])
        return _Plan(status, best, nc, n_valid, n_pruned, bv, bw, bc, ec, cfg.escape_vel,
                     n_best, kmax, (lgx, lgy), (v_min, v_max, w_min, w_max))

    def _plan_reference(self, pose: Pose2D, v: float, w: float, path: F64Array,
                        costmap: Costmap) -> _Plan:
        """The forward part of :meth:`compute` in Python and numpy around the scoring
        (:meth:`_evaluate`): the reference of :meth:`_plan_fused`, and the code for
        costmaps without squared distances."""
        cfg = self.config
        cm = costmap.window(pose.x, pose.y, cfg.window_size)
        local = self.local_path(pose, path)
        if local.shape[0] == 0:
            return _Plan(0)
        cells, remaining = self._path_cells(local, cm)
        if cells.shape[0] == 0:
            return _Plan(1)
        lg = local[-1]
        local_goal = (float(lg[0]), float(lg[1]))
        d_goal = math.hypot(float(lg[0]) - pose.x, float(lg[1]) - pose.y)
        v_min, v_max, w_min, w_max = self._window(v, w, d_goal)
        nv, nw = cfg.vx_samples, cfg.vtheta_samples
        dv, dw = (v_max - v_min) / (nv - 1), (w_max - w_min) / (nw - 1)
        # Forward candidates in the original loop order: per speed, w = 0 then min .. max - dw;
        # then the rotations in place; then the escape reverse.
        vs, ws, raw = kernels.dwa_candidates(v_min, dv, nv, w_min, dw, nw, not self.escaping,
                                             cfg.min_in_place_vel_theta, cfg.escape_vel)
        nf = vs.size - nw - 1
        # Of the forward candidates only the cheapest valid one matters (branch and bound)
        r = self._evaluate(pose, vs, ws, cm, cells, remaining, n_prunable=nf)
        costed = r.cost[:-1]
        n_pruned = int(np.count_nonzero(costed == np.inf))
        n_valid = int(np.count_nonzero((costed >= 0.0) & (costed < np.inf)))

        best = -1
        fc = r.cost[:nf]
        if nf and (fc >= 0.0).any():
            fc_valid = np.where(fc >= 0.0, fc, np.inf)
            best = int(np.argmin(fc_valid))
        # Rotations (original rule): a rotation may replace a forward best if its cost is not
        # higher; after that, any later rotation whose look-ahead point is nearer the goal.
        rc = r.cost[nf:nf + nw]
        lx = r.x_end[nf:nf + nw] + cfg.heading_lookahead * np.cos(r.th_end[nf:nf + nw])
        ly = r.y_end[nf:nf + nw] + cfg.heading_lookahead * np.sin(r.th_end[nf:nf + nw])
        lix, liy = cm.world_to_cell(lx, ly)
        l_in = (lix >= 0) & (lix < cm.width) & (liy >= 0) & (liy < cm.height)
        ahead = self._distances(lix, liy, cells, remaining)[1]
        allowed = ((raw < 0.0) & (not self.stuck_left)) | ((raw > 0.0) & (not self.stuck_right))
        elig = (rc >= 0.0) & l_in & allowed
        best_cost = float(r.cost[best]) if best >= 0 else -1.0
        first_ok = elig & ((rc <= best_cost) | (best < 0))
        if first_ok.any():
            j0 = int(np.argmax(first_ok))
            cand = np.where(elig & (np.arange(nw) >= j0), ahead, np.inf)
            best = nf + int(np.argmin(cand))
        e = vs.size - 1
        sel = best if best >= 0 else e
        return _Plan(2, best, int(vs.size), n_valid, n_pruned, float(vs[sel]), float(ws[sel]),
                     float(r.cost[best]) if best >= 0 else -1.0, float(r.cost[e]),
                     float(vs[e]), int(r.n[sel]), r.kmax, local_goal,
                     (v_min, v_max, w_min, w_max))

    def _reset_flags(self, pose: Pose2D) -> None:
        cfg = self.config
        if math.hypot(pose.x - self.prev_xy[0], pose.y - self.prev_xy[1]) \
                > cfg.oscillation_reset_dist:
            self.rotating_left = self.rotating_right = False
            self.stuck_left = self.stuck_right = False
        ex, ey, eth = self.escape_pose
        if (math.hypot(pose.x - ex, pose.y - ey) > cfg.escape_reset_dist
                or abs(wrap_angle(pose.theta - eth)) > cfg.escape_reset_theta):
            self.escaping = False

    def _rotate_to_goal(self, dyaw: float, w: float) -> float:
        """TrajectoryPlannerROS::rotateToGoal: turn rate (rad/s) towards a heading error."""
        cfg = self.config
        dt = 1.0 / cfg.controller_frequency
        lo, hi, mn = cfg.min_vel_theta, cfg.max_vel_theta, cfg.min_in_place_vel_theta

        def clamp_in_place(x: float) -> float:
            return min(hi, max(mn, x)) if x > 0.0 else max(lo, min(-mn, x))

        wt = clamp_in_place(dyaw)
        max_acc = abs(w) + cfg.acc_lim_theta * dt
        min_acc = abs(w) - cfg.acc_lim_theta * dt
        wt = math.copysign(min(max(abs(wt), min_acc), max_acc), wt)
        wt = math.copysign(min(math.sqrt(2.0 * cfg.acc_lim_theta * abs(dyaw)), abs(wt)), wt)
        return clamp_in_place(wt)
