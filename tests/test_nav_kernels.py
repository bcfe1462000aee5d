"""The compiled navigation kernels reproduce the numpy/scipy code they replace, bit for bit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from nav_testlib import LASER_ANGLES, MOUNT, box_map, raycast
from scipy import ndimage

from ocu_server.geometry import Pose2D
from ocu_server.nav import edt_kernels, kernels
from ocu_server.nav.costmap import (
    SQ_FAR,
    Costmap,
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


def _maze() -> StaticCostmap:
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3)])
    return StaticCostmap.from_map(world)


@pytest.mark.parametrize("dup", [False, True])
@pytest.mark.parametrize("local", [False, True])
def test_compiled_rollout_scoring_equals_numpy(local: bool, dup: bool) -> None:
    """The compiled DWA scoring (costmaps with squared distances) and the numpy code (the
    same costmap without them) give identical costs, near and away from walls, in the static
    and in the laser-marked local costmap, and end points within 1e-12 m / rad (the kernel's
    sin/cos come from a rotation recurrence, numpy's from a sin and a cos per point)."""
    cm = _maze()
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3),
                               (0.9, 3.0, 1.0, 3.1)])  # an unmapped box for the laser
    lc = LocalCostmap(CostmapConfig(), cm)
    dwa = DwaPlanner()
    rng = np.random.default_rng(11)
    path = np.column_stack([np.linspace(0.5, 4.5, 200), np.full(200, 0.7)])
    n_checked = n_collided = n_valid = 0
    worst = 0.0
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
        speeds = np.linspace(v0, v0 + 0.1, 13)
        rot = np.linspace(-0.8, 0.8, 20)
        if dup:
            speeds = np.where(rng.random(13) < 0.6, v0, speeds)
            rot = np.where(np.abs(rot) < 0.4, np.copysign(0.4, rot), rot)
        vs = np.concatenate([np.repeat(speeds, 20), np.zeros(20), [-0.1]])
        ws = np.concatenate([np.tile(np.linspace(-0.8, 0.8, 20), 13), rot, [0.0]])
        a = dwa._evaluate(pose, vs, ws, win, cells, remaining)
        b = dwa._evaluate(pose, vs, ws, plain, cells, remaining)
        assert np.array_equal(a.cost, b.cost)
        assert np.abs(a.x_end - b.x_end).max() < 1e-12
        assert np.abs(a.y_end - b.y_end).max() < 1e-12
        assert np.array_equal(a.th_end, b.th_end)  # theta0 + w t, computed the same way
        worst = max(worst, float(np.abs(a.x_end - b.x_end).max()),
                    float(np.abs(a.y_end - b.y_end).max()))
        best = int(np.argmin(np.where(a.cost >= 0.0, a.cost, np.inf)))
        traj = a.trajectory(best)  # the chosen rollout against the closed-form arc
        v, w, n = float(vs[best]), float(ws[best]), int(a.n[best])
        t = np.minimum(np.arange(a.kmax), n - 1) * (1.5 / n)
        th = pose.theta + w * t
        if abs(w) < 1e-9:
            ref_x, ref_y = pose.x + v * t * math.cos(pose.theta), \
                pose.y + v * t * math.sin(pose.theta)
        else:
            ref_x = pose.x + v / w * (np.sin(th) - math.sin(pose.theta))
            ref_y = pose.y - v / w * (np.cos(th) - math.cos(pose.theta))
        assert traj.shape == (a.kmax, 3) and np.array_equal(traj[:, 2], th)
        assert np.abs(traj[:, 0] - ref_x).max() < 1e-12
        assert np.abs(traj[:, 1] - ref_y).max() < 1e-12
        n_checked += 1
        n_collided += int(np.count_nonzero(a.cost < 0.0))
        n_valid += int(np.count_nonzero(a.cost >= 0.0))
    assert n_checked > 20 and n_collided > 100 and n_valid > 100
    assert worst > 0.0  # the recurrence is a numerical change, not bit-identical


@pytest.mark.parametrize("dup", [False, True])
@pytest.mark.parametrize("local", [False, True])
def test_pruned_scoring_keeps_the_cheapest_valid_rollout(local: bool, dup: bool) -> None:
    """Branch and bound over the forward candidates: the cheapest valid one (first on ties)
    and its cost are those of costing every candidate; every costed candidate has its full
    cost; a pruned one (cost inf) costs more than the cheapest; the others are never pruned.
    ``dup``: repeated candidates (some speeds equal, as a window with v_min = v_max makes
    them; the rotations clamped to +-0.4 as min_in_place does), whose outcomes are derived
    from the first copy's."""
    cm = _maze()
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3),
                               (0.9, 3.0, 1.0, 3.1)])
    lc = LocalCostmap(CostmapConfig(), cm)
    dwa = DwaPlanner()
    rng = np.random.default_rng(12)
    path = np.column_stack([np.linspace(0.5, 4.5, 200), np.full(200, 0.7)])
    n_checked = n_pruned = 0
    for _ in range(60):
        pose = Pose2D(float(rng.uniform(0.35, 4.65)), float(rng.uniform(0.35, 3.65)),
                      float(rng.uniform(-math.pi, math.pi)))
        src = lc.update(pose, raycast(world, pose), LASER_ANGLES, MOUNT) if local else cm
        win = src.window(pose.x, pose.y, 4.0)
        cells, remaining = dwa._path_cells(dwa.local_path(pose, path), win)
        if cells.shape[0] == 0:
            continue
        v0 = float(rng.uniform(0.1, 0.3))
        speeds = np.linspace(v0, v0 + 0.1, 13)
        rot = np.linspace(-0.8, 0.8, 20)
        if dup:
            speeds = np.where(rng.random(13) < 0.6, v0, speeds)
            rot = np.where(np.abs(rot) < 0.4, np.copysign(0.4, rot), rot)
        vs = np.concatenate([np.repeat(speeds, 20), np.zeros(20), [-0.1]])
        ws = np.concatenate([np.tile(np.linspace(-0.8, 0.8, 20), 13), rot, [0.0]])
        nf = 260
        full = dwa._evaluate(pose, vs, ws, win, cells, remaining)
        pruned = dwa._evaluate(pose, vs, ws, win, cells, remaining, n_prunable=nf)
        assert np.isfinite(full.cost).all()
        skipped = pruned.cost == np.inf
        assert not skipped[nf:].any()
        assert np.array_equal(pruned.cost[~skipped], full.cost[~skipped])
        for arr in ("x_end", "y_end", "th_end", "n"):
            assert np.array_equal(getattr(pruned, arr), getattr(full, arr))
        fc = np.where(full.cost[:nf] >= 0.0, full.cost[:nf], np.inf)
        pc = np.where(pruned.cost[:nf] >= 0.0, pruned.cost[:nf], np.inf)
        if np.isfinite(fc).any():
            assert int(np.argmin(pc)) == int(np.argmin(fc))
            assert pc.min() == fc.min()
            lost = full.cost[:nf][skipped[:nf]]  # a collision, or dearer than the cheapest
            assert ((lost == -1.0) | (lost > fc.min())).all()
        else:
            assert not skipped.any()
        n_checked += 1
        n_pruned += int(np.count_nonzero(skipped))
    assert n_checked > 30 and n_pruned > 1000


def test_warm_up_compiles_every_kernel() -> None:
    assert kernels.warm_up() >= 0.0
    for f in (kernels.squared_edt, kernels.score_rollouts,
              kernels.rollout_trajectory, kernels.path_distances):
        assert f.signatures


def test_any_exposed_equals_numpy() -> None:
    """The compiled exposure test (does an open cell touch unknown space?) equals the numpy
    dilation it replaced, on random masks of every density."""
    from ocu_server.nav.costmap import _exposed
    rng = np.random.default_rng(5)
    n_true = 0
    for _ in range(2000):
        h, w = (int(x) for x in rng.integers(1, 14, 2))
        unknown = rng.random((h, w)) < rng.random()
        lethal = (rng.random((h, w)) < rng.random()) & ~unknown
        want = _exposed(unknown, lethal)
        assert kernels._any_exposed(unknown, lethal) == want
        n_true += int(want)
    assert 200 < n_true < 1800


class _NumpyLocal(LocalCostmap):
    """The local costmap's update as numpy code (the implementation before the compiled
    one): the reference the compiled roll / clearing / marking / footprint clearing /
    window composition must reproduce bit for bit."""

    def _roll_to(self, pose: Pose2D) -> None:
        res = self.config.resolution
        ix0 = math.floor((pose.x - self._gx) / res) - self.n // 2
        iy0 = math.floor((pose.y - self._gy) / res) - self.n // 2
        if self._ix0 is not None and self._iy0 is not None:
            dx, dy = ix0 - self._ix0, iy0 - self._iy0
            if dx or dy:
                moved = np.zeros_like(self._obstacles)
                if abs(dx) < self.n and abs(dy) < self.n:
                    src = self._obstacles[max(dy, 0):self.n + min(dy, 0),
                                          max(dx, 0):self.n + min(dx, 0)]
                    moved[max(-dy, 0):self.n + min(-dy, 0),
                          max(-dx, 0):self.n + min(-dx, 0)] = src
                self._obstacles = moved
        self._ix0, self._iy0 = ix0, iy0

    def update(self, pose: Pose2D, ranges: np.ndarray, angles: np.ndarray,
               laser_offset: Pose2D = MOUNT, range_max: float = 30.0) -> Costmap:
        cfg = self.config
        res = cfg.resolution
        self._roll_to(pose)
        assert self._ix0 is not None and self._iy0 is not None
        r = np.asarray(ranges, dtype=np.float64)
        a = np.asarray(angles, dtype=np.float64)
        lp = pose.compose(laser_offset.x, laser_offset.y, laser_offset.theta)
        ox, oy = self._gx + self._ix0 * res, self._gy + self._iy0 * res
        if r.size >= 2:
            oyi, oxi = np.nonzero(self._obstacles)
            if oyi.size:
                centres = (np.arange(self.n, dtype=np.float32) + np.float32(0.5)) \
                    * np.float32(res)
                dx = centres[oxi] + np.float32(ox - lp.x)
                dy = centres[oyi] + np.float32(oy - lp.y)
                c, s = np.float32(math.cos(lp.theta)), np.float32(math.sin(lp.theta))
                fx, fy = c * dx + s * dy, c * dy - s * dx
                rho = np.hypot(fx, fy)
                phi = np.arctan2(fy, fx)
                step = (a[-1] - a[0]) / (a.size - 1)
                k = np.rint((phi - a[0]) / step).astype(np.intp)
                in_fov = (k >= 0) & (k < a.size)
                beam = np.where(in_fov, r[np.clip(k, 0, a.size - 1)], 0.0)
                limit = np.minimum(beam - 0.5 * res, cfg.raytrace_range)
                cleared = in_fov & (rho < limit)
                self._obstacles[oyi[cleared], oxi[cleared]] = False
        hit = np.isfinite(r) & (r < min(cfg.obstacle_range, range_max - 1e-6))
        if hit.any():
            px = lp.x + r[hit] * np.cos(lp.theta + a[hit])
            py = lp.y + r[hit] * np.sin(lp.theta + a[hit])
            ix = np.floor((px - ox) / res).astype(np.intp)
            iy = np.floor((py - oy) / res).astype(np.intp)
            ok = (ix >= 0) & (ix < self.n) & (iy >= 0) & (iy < self.n)
            self._obstacles[iy[ok], ix[ok]] = True
        if cfg.footprint_clearing_enabled:
            self._clear_footprint(pose, ox, oy)
        return self._rebuild()

    def _clear_footprint(self, pose: Pose2D, ox: float, oy: float) -> None:
        res = self.config.resolution
        k = math.ceil(self.config.circumscribed_radius / res) + 1
        cx, cy = math.floor((pose.x - ox) / res), math.floor((pose.y - oy) / res)
        x0, x1 = max(cx - k, 0), min(cx + k + 1, self.n)
        y0, y1 = max(cy - k, 0), min(cy + k + 1, self.n)
        if x0 >= x1 or y0 >= y1:
            return
        yy, xx = np.nonzero(self._obstacles[y0:y1, x0:x1])
        gx = ox + (xx + x0 + 0.5) * res - pose.x
        gy = oy + (yy + y0 + 0.5) * res - pose.y
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        fx = c * gx + s * gy
        fy = -s * gx + c * gy
        inside = np.ones(fx.shape, dtype=np.bool_)
        for (ax, ay), (bx, by) in self._edges:
            cross = (bx - ax) * (fy - ay) - (by - ay) * (fx - ax)
            inside &= cross * self._area2 >= 0.0
        self._obstacles[yy[inside] + y0, xx[inside] + x0] = False

    def _rebuild(self) -> Costmap:
        cfg = self.config
        res = cfg.resolution
        assert self._ix0 is not None and self._iy0 is not None
        lethal = self._obstacles.copy()
        st = self.static
        assert st is not None and st.lethal_mask is not None and st.unknown_mask is not None
        off_x = round((self._gx + self._ix0 * res - st.origin_x) / res)
        off_y = round((self._gy + self._iy0 * res - st.origin_y) / res)
        s_leth = np.zeros_like(lethal)
        s_unk = np.ones_like(lethal)
        sx0, sy0 = max(off_x, 0), max(off_y, 0)
        sx1, sy1 = min(off_x + self.n, st.width), min(off_y + self.n, st.height)
        if sx1 > sx0 and sy1 > sy0:
            win = (slice(sy0 - off_y, sy1 - off_y), slice(sx0 - off_x, sx1 - off_x))
            s_leth[win] = st.lethal_mask[sy0:sy1, sx0:sx1]
            s_unk[win] = st.unknown_mask[sy0:sy1, sx0:sx1]
        lethal |= s_leth
        cost, dist, sq = inflate_sq(lethal, res, self._r_ins, cfg.inflation_radius,
                                    cfg.cost_scaling_factor, s_unk & ~lethal)
        self._costmap = Costmap(cost, res, self._gx + self._ix0 * res,
                                self._gy + self._iy0 * res, dist, sq)
        return self._costmap


def test_compiled_local_costmap_update_equals_numpy() -> None:
    """A drive through a maze (with an unmapped box, laser noise, dropped beams, the window
    partly off the map) gives the same obstacle layer and the same costs / distances with the
    compiled update as with the numpy code it replaced."""
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3),
                               (0.9, 3.0, 1.0, 3.1)])
    static = StaticCostmap.from_map(box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6),
                                                       (3.0, 1.4, 3.1, 4.0)]))
    fast, ref = LocalCostmap(CostmapConfig(), static), _NumpyLocal(CostmapConfig(), static)
    rng = np.random.default_rng(2)
    pose = Pose2D(0.6, 0.6, 0.3)
    n_marked = n_cleared = 0
    for i in range(120):
        pose = Pose2D(float(np.clip(pose.x + rng.normal(0.0, 0.06), 0.3, 4.7)),
                      float(np.clip(pose.y + rng.normal(0.0, 0.06), 0.3, 3.7)),
                      float(pose.theta + rng.normal(0.0, 0.2)))
        ranges = raycast(world, pose) + rng.normal(0.0, 0.02, LASER_ANGLES.size)
        ranges[rng.random(LASER_ANGLES.size) < 0.05] = np.inf  # dropped beams
        if i % 10 == 9:  # a scan-less tick: roll only
            a_cm = fast.update(pose, np.empty(0), np.empty(0))
            b_cm = ref.update(pose, np.empty(0), np.empty(0))
        else:
            before = fast.obstacles
            a_cm = fast.update(pose, ranges, LASER_ANGLES, MOUNT)
            b_cm = ref.update(pose, ranges, LASER_ANGLES, MOUNT)
            n_cleared += int(np.count_nonzero(before & ~fast.obstacles))
        assert np.array_equal(fast.obstacles, ref.obstacles)
        assert (a_cm.origin_x, a_cm.origin_y) == (b_cm.origin_x, b_cm.origin_y)
        assert np.array_equal(a_cm.data, b_cm.data)
        assert np.array_equal(a_cm.distance, b_cm.distance)
        assert np.array_equal(a_cm.sq_distance, b_cm.sq_distance)
        n_marked += int(np.count_nonzero(fast.obstacles))
    assert n_marked > 1000 and n_cleared > 50


def test_densify_equals_numpy_interp() -> None:
    """The compiled path densification equals np.interp at np.append(np.arange(0, L, step),
    L) on random polylines (with repeated points, i.e. zero-length segments)."""
    rng = np.random.default_rng(8)
    for _ in range(500):
        n = int(rng.integers(1, 60))
        pts = np.cumsum(rng.normal(0.0, 0.05, (n, 2)), axis=0) + rng.uniform(-5, 5, 2)
        if n > 2:
            pts[rng.integers(1, n)] = pts[rng.integers(0, n - 1)]  # a repeat / jump back
            k = int(rng.integers(1, n))
            pts[k] = pts[k - 1]
        px, py = pts[:, 0].copy(), pts[:, 1].copy()
        s = np.empty(n)
        s[0] = 0.0
        np.cumsum(np.hypot(np.diff(px), np.diff(py)), out=s[1:])
        step = float(rng.choice([0.0125, 0.01, 0.05]))
        q = np.append(np.arange(0.0, s[-1], step), s[-1])
        qx, qy = kernels.densify(s, px, py, step)
        assert np.array_equal(qx, np.interp(q, s, px))
        assert np.array_equal(qy, np.interp(q, s, py))


def _same_debug(a: object, b: object) -> None:
    for f in dataclasses.fields(a):  # type: ignore[arg-type]
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert x is not None and y is not None and np.array_equal(x, y), f.name
        else:
            assert x == y, f.name


_STATE = ("xy_latched", "rotating_to_goal", "escaping", "escape_pose", "prev_xy",
          "rotating_left", "rotating_right", "stuck_left", "stuck_right")


@pytest.mark.parametrize("local", [False, True])
def test_fused_dwa_plan_equals_reference(local: bool) -> None:
    """``DwaPlanner.compute`` with the fused kernel (``kernels.dwa_plan`` on a window of the
    padded static map or on the local costmap) equals the reference Python code
    (``_plan_reference``: ``costmap.window`` copies, ``local_path``, ``_path_cells``,
    ``_evaluate``, numpy's rotation rule) in everything it returns and in the planner's
    state, along random drives (escape, anti-oscillation flags, the path partly outside the
    window, near the map's edge and off it)."""
    cm = _maze()
    world = box_map(5.0, 4.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0), (2.2, 1.0, 2.5, 1.3),
                               (0.9, 3.0, 1.0, 3.1)])
    big = StaticCostmap.from_map(box_map(9.0, 7.0, [(1.5, 0.0, 1.6, 2.6), (3.0, 1.4, 3.1, 4.0),
                                                    (5.0, 3.0, 5.2, 7.0)]))
    rng = np.random.default_rng(21)
    fused, ref = DwaPlanner(), DwaPlanner()
    ref.fused = False
    lc = LocalCostmap(CostmapConfig(), cm)
    states: dict[str, int] = {}
    n_moves = 0
    for episode in range(30):
        fused.reset()
        ref.reset()
        src_map = big if episode % 2 else cm
        pose = Pose2D(float(rng.uniform(-0.5, src_map.width * 0.025 + 0.5)),
                      float(rng.uniform(-0.5, src_map.height * 0.025 + 0.5)),
                      float(rng.uniform(-math.pi, math.pi)))
        k = int(rng.integers(2, 300))
        gx, gy = rng.uniform(0.3, 4.7), rng.uniform(0.3, 3.7)
        dx = 2.6 if episode % 5 == 0 else 0.3  # sometimes the path starts outside the window
        path = np.ascontiguousarray(np.column_stack([np.linspace(pose.x + dx, gx + dx, k),
                                                     np.linspace(pose.y - 0.2, gy, k)]))
        v, w = float(rng.uniform(0.0, 0.4)), float(rng.uniform(-0.8, 0.8))
        for _ in range(12):
            if local and episode % 2 == 0:
                src = lc.update(pose, raycast(world, pose), LASER_ANGLES, MOUNT)
            else:
                src = src_map
            a = fused.compute(pose, v, w, path, src, 0.3)
            b = ref.compute(pose, v, w, path, src, 0.3)
            assert a[0] == b[0] and a[1] == b[1]
            _same_debug(a[2], b[2])
            for name in _STATE:
                assert getattr(fused, name) == getattr(ref, name), name
            states[a[2].state] = states.get(a[2].state, 0) + 1
            cmd = a[0]
            if a[2].state == "moving":
                n_moves += 1
            pose = Pose2D(pose.x + 0.1 * cmd.v * math.cos(pose.theta),
                          pose.y + 0.1 * cmd.v * math.sin(pose.theta),
                          pose.theta + 0.1 * cmd.w + float(rng.normal(0.0, 0.05)))
            v, w = cmd.v, cmd.w
    assert n_moves > 100 and states.get("no_path", 0) > 0, states


def test_window_source_equals_window() -> None:
    """A window of the padded static map holds exactly the window's copy, inside the map,
    across its edges and off it (then the copy itself)."""
    cm = _maze()
    rng = np.random.default_rng(4)
    for _ in range(200):
        x, y = float(rng.uniform(-3.0, 8.0)), float(rng.uniform(-3.0, 7.0))
        size = float(rng.choice([1.0, 2.0, 4.0]))
        win = cm.window(x, y, size)
        src = cm.window_source(x, y, size)
        assert src is not None and win.distance is not None and win.sq_distance is not None
        sl = (slice(src.off_y, src.off_y + src.height), slice(src.off_x, src.off_x + src.width))
        assert (src.origin_x, src.origin_y, src.width, src.height) == (
            win.origin_x, win.origin_y, win.width, win.height)
        assert np.array_equal(src.data[sl], win.data)
        assert np.array_equal(src.distance[sl], win.distance)
        assert np.array_equal(src.sq_distance[sl], win.sq_distance)


def test_local_path_span_equals_numpy() -> None:
    rng = np.random.default_rng(8)
    fused, ref = DwaPlanner(), DwaPlanner()
    ref.fused = False
    for _ in range(500):
        n = int(rng.integers(0, 60))
        path = np.ascontiguousarray(rng.uniform(-4.0, 4.0, (n, 2)).cumsum(axis=0) * 0.1)
        pose = Pose2D(float(rng.uniform(-1, 1)), float(rng.uniform(-1, 1)), 0.0)
        assert np.array_equal(fused.local_path(pose, path), ref.local_path(pose, path))


def test_roll_compose_and_copy_kernels_equal_the_array_versions() -> None:
    """``roll_into`` equals ``roll_window``, ``compose_into`` equals ``compose_window`` (and
    reports whether any cell is lethal / unknown), ``inflate_window_known`` on its flags equals
    ``inflate_sq``, ``copy_if_changed`` detects every single-cell change (any size)."""
    rng = np.random.default_rng(9)
    lut = _cost_table(0.025, 0.21, 0.55, 10.0)
    for it in range(300):
        h, w = (int(x) for x in rng.integers(1, 40, 2))
        ob = rng.random((h, w)) < rng.choice([0.0, 0.05, 0.5])
        dx, dy = (int(x) for x in rng.integers(-45, 45, 2))
        if it % 2:
            dx, dy = dx // 10, dy // 10
        dst = rng.random((h, w)) < 0.5
        kernels.roll_into(ob, dst, dx, dy)
        assert np.array_equal(dst, kernels.roll_window(ob, dx, dy))
        sh, sw = (int(x) for x in rng.integers(0, 50, 2))
        sl = rng.random((sh, sw)) < 0.2
        su = (rng.random((sh, sw)) < 0.3) & ~sl
        ox, oy = (int(x) for x in rng.integers(-30, 30, 2))
        use = bool(it % 5)
        want_l, want_u = kernels.compose_window(ob, sl, su, ox, oy, use)
        le, un = rng.random((h, w)) < 0.5, rng.random((h, w)) < 0.5
        any_l, any_u = kernels.compose_into(ob, sl, su, ox, oy, use, le, un)
        assert np.array_equal(le, want_l) and np.array_equal(un, want_u)
        assert (any_l, any_u) == (bool(want_l.any()), bool(want_u.any()))
        got = edt_kernels.inflate_window_known(le, un, lut, 0.025, any_l, any_u)
        for x, y in zip(got, inflate_sq(le, 0.025, 0.21, 0.55, 10.0, un), strict=True):
            assert x.dtype == y.dtype and np.array_equal(x, y)
        a = rng.random((h, w)) < 0.5
        b = a.copy()
        assert not kernels.copy_if_changed(a, b)
        b[rng.integers(h), rng.integers(w)] ^= True
        assert kernels.copy_if_changed(a, b) and np.array_equal(a, b)


def test_sq_thresholds_split_the_distances() -> None:
    """The scoring's integer thresholds on squared cell distances give the same answers as
    comparing the float32 distances a costmap holds."""
    for res in (0.025, 0.05, 0.1, 0.0333):
        for band in (0.0, 0.01, 0.3, 0.3283, 1.7):
            s_band, s_uns = kernels._sq_thresholds(res, band, band)
            sq = np.arange(4 * max(s_band, s_uns) + 10)
            d = (np.sqrt(sq.astype(np.float32)) * np.float32(res)).astype(np.float64)
            assert np.array_equal(sq < s_band, d < band)
            assert np.array_equal(sq < s_uns, d <= band)
    # bands exactly at a held distance and next to it (the search starts from an estimate)
    rng = np.random.default_rng(4)
    for _ in range(300):
        res = float(rng.choice([0.025, 0.05, 0.0333, 0.1]))
        k = int(rng.integers(0, 3000))
        exact = float(np.float64(np.sqrt(np.float32(k)) * np.float32(res)))
        for band in (exact, np.nextafter(exact, 0.0), np.nextafter(exact, 1.0)):
            s_band, s_uns = kernels._sq_thresholds(res, float(band), float(band))
            sq = np.arange(max(s_band, s_uns) + 10)
            d = (np.sqrt(sq.astype(np.float32)) * np.float32(res)).astype(np.float64)
            assert np.array_equal(sq < s_band, d < band)
            assert np.array_equal(sq < s_uns, d <= band)


def test_path_distances_along_equals_path_distances() -> None:
    """The skipping search along the path gives the brute-force distances (the last nearest
    cell on ties) for paths made by ``path_cells`` (leaving and re-entering the window) and
    falls back to the brute force for other ``remaining`` lengths."""
    rng = np.random.default_rng(13)
    n_long = 0
    for it in range(400):
        k = int(rng.integers(1, 40))
        pts = np.cumsum(rng.normal(0.0, 0.3, (k, 2)), axis=0) + 2.0
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
        px, py = kernels.densify(s, np.ascontiguousarray(pts[:, 0]),
                                 np.ascontiguousarray(pts[:, 1]), 0.0125) if k > 1 \
            else (pts[:, 0].copy(), pts[:, 1].copy())
        cells, remaining = kernels.path_cells(px, py, 0.0, 0.0, 0.025, 160, 160)
        if cells.shape[0] == 0:
            continue
        n_long += int(cells.shape[0] > 100)
        qx = rng.integers(-20, 180, 300).astype(np.intp)
        qy = rng.integers(-20, 180, 300).astype(np.intp)
        if it % 3 == 0:  # queries near the path, as the DWA's end points are
            pick = rng.integers(0, cells.shape[0], 300)
            qx = (cells[pick, 0] + rng.integers(-3, 4, 300)).astype(np.intp)
            qy = (cells[pick, 1] + rng.integers(-3, 4, 300)).astype(np.intp)
        cx, cy = np.ascontiguousarray(cells[:, 0]), np.ascontiguousarray(cells[:, 1])
        want = kernels.path_distances(qx, qy, cx, cy, remaining)
        got = kernels.path_distances_along(qx, qy, cx, cy, remaining)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
        bogus = remaining[::-1].copy()
        got = kernels.path_distances_along(qx, qy, cx, cy, bogus)
        want = kernels.path_distances(qx, qy, cx, cy, bogus)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
    assert n_long > 50


def test_path_distances_packed_equals_path_distances() -> None:
    """The packed brute force (int32 keys, the cells that cannot be nearest left out) gives
    ``path_distances``' values (the last nearest cell on ties) for random paths and queries,
    including paths with repeated and crossing cells, any ``remaining``, and the fall-backs
    (coordinates spanning >= 32767 cells, more than 65535 path cells)."""
    rng = np.random.default_rng(21)
    for it in range(600):
        npath = int(rng.integers(1, 200))
        spread = int(rng.choice([3, 30, 300]))
        px = rng.integers(-spread, spread, npath).astype(np.intp)
        py = rng.integers(-spread, spread, npath).astype(np.intp)
        if it % 2:  # a walk, as path_cells makes them
            px = np.cumsum(rng.integers(-1, 2, npath)).astype(np.intp)
            py = np.cumsum(rng.integers(-1, 2, npath)).astype(np.intp)
        remaining = rng.random(npath) * 100.0
        nq = int(rng.integers(1, 300))
        qx = (rng.integers(-spread, spread, nq) + (px[0] if it % 3 == 0 else 0)).astype(np.intp)
        qy = rng.integers(-spread, spread, nq).astype(np.intp)
        want = kernels.path_distances(qx, qy, px, py, remaining)
        got = kernels.path_distances_packed(qx, qy, px, py, remaining)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
    # fall-backs: a coordinate span too large for the keys, too many path cells
    px = np.array([0, 40000], dtype=np.intp)
    py = np.array([0, 5], dtype=np.intp)
    q = np.array([39990, 3], dtype=np.intp)
    want = kernels.path_distances(q, q, px, py, np.array([3.0, 0.0]))
    got = kernels.path_distances_packed(q, q, px, py, np.array([3.0, 0.0]))
    assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
    px = np.zeros(70000, dtype=np.intp)
    py = np.zeros(70000, dtype=np.intp)
    rem = np.arange(70000, dtype=np.float64)[::-1].copy()
    got = kernels.path_distances_packed(q, q, px, py, rem)
    want = kernels.path_distances(q, q, px, py, rem)
    assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])


def test_cell_of_equals_floor_division() -> None:
    """``_cell_of(a, 1 / res, res)`` is ``floor(a / res)`` exactly, also next to cell
    boundaries (multiples of ``res`` and their neighbouring floats), for large ``a`` and
    for NaN-free extremes."""
    rng = np.random.default_rng(5)
    for res in (0.025, 0.05, 0.1, 0.01, 0.3, 1.0 / 3.0, 0.0125):
        inv = 1.0 / res
        a = np.concatenate([
            rng.uniform(-20.0, 20.0, 20000), rng.uniform(-1e5, 1e5, 2000) * res,
            rng.integers(-2000, 2000, 4000) * res, rng.uniform(-1e9, 1e9, 200)])
        b = np.concatenate([a, np.nextafter(a, np.inf), np.nextafter(a, -np.inf)])
        for x in b:
            assert kernels._cell_of(float(x), inv, res) == math.floor(x / res), (x, res)


def test_heap_order_is_the_stable_sort() -> None:
    """The DWA's heap of candidates (``_sift_down``) pops them in the order of numpy's
    stable argsort of their A values (ties by index), as the scoring's order was."""
    rng = np.random.default_rng(8)
    for _ in range(300):
        n = int(rng.integers(1, 300))
        key = np.round(rng.random(n) * rng.choice([3, 30, 1000])) * 0.72
        heap = np.arange(n, dtype=np.intp)
        for i in range(n // 2 - 1, -1, -1):
            kernels._sift_down(heap, n, i, key)
        out = []
        size = n
        while size > 0:
            out.append(int(heap[0]))
            size -= 1
            if size > 0:
                heap[0] = heap[size]
                kernels._sift_down(heap, size, 0, key)
        assert out == np.argsort(key, kind="stable").tolist()


def test_cost_at_equals_numpy() -> None:
    """The compiled ``Costmap.cost_at`` equals the numpy look-up (255 off the grid; NaN and
    huge coordinates included)."""
    cm = _maze()
    rng = np.random.default_rng(17)
    x = np.concatenate([rng.uniform(-1.0, 6.0, 3000), [np.nan, 1e300, -1e300, 0.0, 5.0]])
    y = np.concatenate([rng.uniform(-1.0, 5.0, 3000), [1.0, 1.0, 1.0, np.nan, 4.0]])
    ok = np.isfinite(x) & np.isfinite(y) & (np.abs(x) < 1e6) & (np.abs(y) < 1e6)
    ix, iy = cm.world_to_cell(x[ok], y[ok])
    inside = (ix >= 0) & (ix < cm.width) & (iy >= 0) & (iy < cm.height)
    want = np.full(ix.shape, 255, dtype=np.uint8)
    want[inside] = cm.data[iy[inside], ix[inside]]
    got = cm.cost_at(x, y)
    assert np.array_equal(got[ok], want)
    assert (got[~ok] == 255).all()
    assert np.array_equal(cm.cost_at(x[:5].reshape(5, 1), y[:5].reshape(5, 1)).ravel(),
                          cm.cost_at(x[:5], y[:5]))


def test_static_costmap_pickles_without_its_padded_copy() -> None:
    import pickle
    cm = _maze()
    assert cm.window_source(2.0, 2.0, 1.0) is not None and cm._pad is not None
    back = pickle.loads(pickle.dumps(cm))
    assert back._pad is None and np.array_equal(back.data, cm.data)
    a, b = cm.window_source(2.0, 2.0, 1.0), back.window_source(2.0, 2.0, 1.0)
    assert a is not None and b is not None and (a.off_x, a.off_y) == (b.off_x, b.off_y)
    assert np.array_equal(a.data, b.data)
