"""The compiled global-planner, laser and particle-filter kernels reproduce the numpy code they
replace, bit for bit (the numpy references are kept next to them)."""

from __future__ import annotations

import math

import numba
import numpy as np
from nav_testlib import box_map
from skimage.graph import MCP_Geometric

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D, wrap_angle
from ocu_server.nav import global_planner, localization_kernels, planner_kernels
from ocu_server.nav.costmap import Costmap, StaticCostmap
from ocu_server.nav.global_planner import GlobalPlanner
from ocu_server.nav.localization import ParticleFilter
from ocu_server.sim import laser_kernels
from ocu_server.sim.laser import Laser


def _free_points(gp: GlobalPlanner, rng: np.random.Generator, k: int) -> list[tuple[float, float]]:
    """``k`` random world points on passable planning cells."""
    rr, cc = np.nonzero(np.isfinite(gp.traversal))
    pick = rng.choice(rr.size, k)
    return [(gp.origin_x + (cc[i] + rng.random()) * gp.resolution,
             gp.origin_y + (rr[i] + rng.random()) * gp.resolution) for i in pick]


def test_traceback_equals_skimage_traceback() -> None:
    arena = load_arena("sim_maze")
    gp = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
    rng = np.random.default_rng(3)
    for gx, gy in _free_points(gp, rng, 3):
        assert gp.set_goal(gx, gy)
        mcp = MCP_Geometric(gp.traversal, fully_connected=True)
        mcp.find_costs([gp._goal_cell])
        w = gp.grid.shape[1]
        junctions = 0
        for sx, sy in _free_points(gp, rng, 40):
            rc = gp._cell(sx, sy)
            if not np.isfinite(gp.potential[rc]):  # type: ignore[index]
                continue
            got = gp._traceback(rc)
            ref = np.array([r * w + c for r, c in mcp.traceback(rc)][::-1], dtype=np.intp)
            assert np.array_equal(got, ref)
            junctions += gp._junction >= 0
            # the position index holds exactly the current path
            assert np.array_equal(np.flatnonzero(gp._trace_pos >= 0), np.sort(got))
        assert junctions > 0  # the incremental (stop at the previous path) branch was taken


def test_compiled_shortcut_equals_numpy_on_plans() -> None:
    arena = load_arena("sim_maze")
    gp = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
    rng = np.random.default_rng(5)
    n = 0
    for gx, gy in _free_points(gp, rng, 4):
        assert gp.set_goal(gx, gy)
        for sx, sy in _free_points(gp, rng, 25):
            rc = gp._start_cell(sx, sy)
            if rc is None:
                continue
            codes = gp._traceback(rc)
            w = gp.grid.shape[1]
            pts = np.empty((codes.size + 2, 2))
            pts[1:-1, 0] = gp.origin_x + (codes % w + 0.5) * gp.resolution
            pts[1:-1, 1] = gp.origin_y + (codes // w + 0.5) * gp.resolution
            pts[0], pts[-1] = (sx, sy), (gx, gy)
            # jitter some points off their cell centres (the start and the re-used prefixes
            # of incremental plans are not cell centres)
            jit = pts + rng.normal(0.0, 0.02, pts.shape) * (rng.random((pts.shape[0], 1)) < 0.3)
            for p in (pts, jit, pts[: rng.integers(1, pts.shape[0] + 1)]):
                assert np.array_equal(gp._shortcut_anchors(p), gp._shortcut_anchors_numpy(p))
                n += 1
    assert n > 150


def test_compiled_shortcut_equals_numpy_on_random_grids_and_off_grid_points() -> None:
    rng = np.random.default_rng(11)
    m = box_map(4.0, 3.0, [(1.0, 0.5, 1.2, 2.0), (2.5, 1.0, 2.6, 3.0)])
    gp = GlobalPlanner(StaticCostmap.from_map(m))
    for _ in range(300):
        # random cost grids (inscribed / lethal / unknown cells included)
        gp.grid = rng.choice(np.array([0, 10, 50, 120, 252, 253, 254, 255], dtype=np.uint8),
                             size=gp.base_grid.shape, p=[.4, .1, .1, .1, .1, .08, .06, .06])
        k = int(rng.integers(1, 60))
        steps = rng.normal(0.0, 0.05, (k, 2))
        pts = np.cumsum(steps, axis=0) + rng.uniform([-0.5, -0.5], [4.5, 3.5])
        assert np.array_equal(gp._shortcut_anchors(pts), gp._shortcut_anchors_numpy(pts))


def test_planner_incremental_plans_equal_with_cross_checks() -> None:
    """Re-extraction along a walk: the compiled path (and the junction re-use) with the
    module's cross-check on gives the plans it gives with it off."""
    arena = load_arena("sim_maze")
    walks = []
    for check in (False, True):
        rng = np.random.default_rng(8)
        global_planner._CHECK = check
        try:
            gp = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
            wp = arena.scenario.waypoints[arena.scenario.route[1]]
            assert gp.set_goal(wp.x, wp.y)
            start = arena.scenario.waypoints[arena.scenario.route[0]]
            x, y = start.x, start.y
            plans = []
            for _ in range(60):
                path = gp.plan(x, y)
                assert path is not None
                plans.append(path)
                x, y = path[min(4, path.shape[0] - 1)] + rng.normal(0.0, 0.03, 2)
            walks.append(plans)
        finally:
            global_planner._CHECK = False
    assert all(np.array_equal(a, b) for a, b in zip(*walks, strict=True))


@numba.njit(cache=False)
def _hypot(x: float, y: float) -> float:  # pragma: no cover - compiled
    return math.hypot(x, y)


def test_hypot_matches_numpy() -> None:
    """The compiled straightener's segment lengths use math.hypot (C hypot), numpy np.hypot."""
    rng = np.random.default_rng(1)
    a = rng.normal(0.0, 3.0, (4000, 2)) * rng.choice([1e-8, 1e-3, 1.0, 1e3], (4000, 1))
    got = np.array([_hypot(x, y) for x, y in a])
    assert got.tobytes() == np.hypot(a[:, 0], a[:, 1]).tobytes()


def test_laser_scan_equals_numpy_reference() -> None:
    arena = load_arena("sim_maze")
    laser = Laser(arena.world)
    w = arena.world
    rng = np.random.default_rng(4)
    for _ in range(600):
        # poses on and off the map, inside obstacles included
        pose = Pose2D(w.origin_x + rng.uniform(-1.0, w.width * w.resolution + 1.0),
                      w.origin_y + rng.uniform(-1.0, w.height * w.resolution + 1.0),
                      rng.uniform(-7.0, 7.0))
        assert laser.scan(pose).tobytes() == laser.scan_numpy(pose).tobytes()
    # headings exactly at +-pi and on beam boundaries
    for th in (math.pi, -math.pi, 0.0, math.pi / 2, math.radians(0.125)):
        pose = Pose2D(5.0, 3.0, th)
        assert laser.scan(pose).tobytes() == laser.scan_numpy(pose).tobytes()


def test_likelihood_equals_numpy_reference() -> None:
    arena = load_arena("sim_maze")
    pf = ParticleFilter(arena.static_map, rng=np.random.default_rng(0))
    laser = Laser(arena.world)
    rng = np.random.default_rng(2)
    for _ in range(150):
        pose = Pose2D(rng.uniform(-1.0, 12.0), rng.uniform(-1.0, 14.0), rng.uniform(-3.2, 3.2))
        pf.reset(pose, std_xy=float(rng.uniform(0.01, 3.0)), std_theta=1.0)
        r = laser.scan(pose)[pf._beam_idx] * rng.uniform(0.5, 1.5)
        for nb in (30, 29, 17, 9, 8, 7, 3, 1):
            idx = np.sort(rng.choice(30, nb, replace=False))
            got = pf._likelihood(r[idx], pf._beam_ang[idx])
            ref = pf._likelihood_numpy(r[idx], pf._beam_ang[idx])
            assert got.tobytes() == ref.tobytes()


def test_filter_estimate_is_refreshed_after_every_change() -> None:
    arena = load_arena("sim_maze")
    pf = ParticleFilter(arena.static_map, rng=np.random.default_rng(0))
    laser = Laser(arena.world)

    def fresh() -> Pose2D:
        w, p = pf.weights, pf.particles
        th = math.atan2(float(w @ np.sin(p[:, 2])), float(w @ np.cos(p[:, 2])))
        return Pose2D(float(w @ p[:, 0]), float(w @ p[:, 1]), wrap_angle(th))

    pose = Pose2D(2.0, 2.0, 0.3)
    pf.reset(pose)
    assert pf.filter_estimate() == fresh()
    odom = Pose2D(0.0, 0.0, 0.0)
    for k in range(12):
        odom = odom.compose(0.12, 0.0, 0.05)
        pose = pose.compose(0.12, 0.0, 0.05)
        moved = pf.update(odom, laser.scan(pose))
        assert pf.filter_estimate() == fresh(), (k, moved)
    pf.reset(Pose2D(6.0, 5.0, 1.0))
    assert pf.filter_estimate() == fresh()
    assert abs(pf.filter_estimate().x - 6.0) < 0.1


def test_warm_ups() -> None:
    assert planner_kernels.warm_up() >= 0.0
    assert laser_kernels.warm_up() >= 0.0
    assert localization_kernels.warm_up() >= 0.0


def test_cost_to_go_fields_are_reused_only_for_the_same_goal_and_grid() -> None:
    arena = load_arena("sim_maze")
    cm = StaticCostmap.from_map(arena.static_map)
    gp = GlobalPlanner(cm)
    a = arena.scenario.waypoints[arena.scenario.route[1]]
    b = arena.scenario.waypoints[arena.scenario.route[2]]
    start = arena.scenario.waypoints[arena.scenario.route[0]]
    assert gp.set_goal(a.x, a.y)
    first = gp.plan(start.x, start.y)
    pot_a = gp.potential
    assert gp.field_computations == 1
    assert gp.set_goal(b.x, b.y) and gp.field_computations == 2
    assert gp.set_goal(a.x, a.y) and gp.field_computations == 2  # cached
    assert gp.potential is pot_a
    again = gp.plan(start.x, start.y)
    assert first is not None and again is not None and np.array_equal(first, again)
    # an overlay that changes the grid needs a new field; one that changes nothing re-uses it
    same = Costmap(cm.data[40:200, 60:220].copy(), cm.resolution,
                   cm.origin_x + 60 * cm.resolution, cm.origin_y + 40 * cm.resolution)
    assert gp.overlay(same) and gp.field_computations == 2
    window = Costmap(np.maximum(same.data, 120), same.resolution, same.origin_x, same.origin_y)
    assert gp.overlay(window) and gp.field_computations == 3
    fresh = GlobalPlanner(cm)
    fresh.overlay(window, recompute=False)
    assert fresh.set_goal(a.x, a.y)
    assert np.array_equal(fresh.potential, gp.potential)  # type: ignore[arg-type]
    p1, p2 = fresh.plan(start.x, start.y), gp.plan(start.x, start.y)
    assert p1 is not None and p2 is not None and np.array_equal(p1, p2)
    # at most FIELD_CACHE fields are kept
    for wp in arena.scenario.route[:8]:
        w = arena.scenario.waypoints[wp]
        gp.set_goal(w.x, w.y)
    assert len(gp._base_fields) <= global_planner.FIELD_CACHE
    assert len(gp._fields) <= global_planner.OVERLAY_CACHE


def test_compiled_dijkstra_equals_skimage_mcp() -> None:
    """Same potential and predecessors, bit for bit, as skimage's MCP_Geometric (ties
    included: free space is full of equal-cost paths)."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        h, w = (int(v) for v in rng.integers(1, 40, 2))
        m = box_map(1.0, 1.0, [])
        gp = GlobalPlanner(StaticCostmap.from_map(m))
        gp.grid = rng.choice(np.array([0, 0, 0, 1, 30, 60, 200, 253, 254, 255], dtype=np.uint8),
                             size=(h, w))
        gp.traversal = gp._traversal(gp.grid)
        rc = (int(rng.integers(h)), int(rng.integers(w)))
        gp.traversal[rc] = 1.0
        field = gp._dijkstra(rc, True)
        field.settle()
        pot, tb = field.potential, field.tb
        ref_pot, ref_tb = gp._dijkstra_skimage(rc)
        assert pot.tobytes() == ref_pot.tobytes()
        assert np.array_equal(tb, ref_tb)
    arena = load_arena("sim_maze")
    gp = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
    for gx, gy in _free_points(gp, rng, 6):
        rc = gp._cell(gx, gy)
        field = gp._dijkstra(rc, True)
        field.settle()
        ref_pot, ref_tb = gp._dijkstra_skimage(rc)
        assert field.potential.tobytes() == ref_pot.tobytes()
        assert np.array_equal(field.tb, ref_tb)


def test_lazy_dijkstra_settles_cells_exactly_as_the_full_run() -> None:
    """Run until a cell is settled, resume for others in any order: every settled cell has
    the full run's cost and predecessor, so does every cell on its traceback; the queue left
    over finishes to the full field."""
    rng = np.random.default_rng(4)
    arena = load_arena("sim_maze")
    maze = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
    cases = [(maze, maze._cell(gx, gy)) for gx, gy in _free_points(maze, rng, 4)]
    for _ in range(60):
        h, w = (int(v) for v in rng.integers(2, 40, 2))
        gp = GlobalPlanner(StaticCostmap.from_map(box_map(1.0, 1.0, [])))
        gp.grid = rng.choice(np.array([0, 0, 0, 1, 30, 60, 200, 253, 254, 255], dtype=np.uint8),
                             size=(h, w))
        gp.traversal = gp._traversal(gp.grid)
        rc = (int(rng.integers(h)), int(rng.integers(w)))
        gp.traversal[rc] = 1.0
        cases.append((gp, rc))
    for gp, rc in cases:
        h, w = gp.grid.shape
        ref_cum, ref_tb = planner_kernels.dijkstra(gp.traversal, rc[0] * w + rc[1],
                                                   *global_planner._MOVES)
        field = gp._dijkstra(rc, True)
        cum, tb = field.potential.reshape(-1), field.tb
        step = global_planner._MOVES[0] * w + global_planner._MOVES[1]
        for target in rng.integers(0, h * w, 12):
            field.settle(int(target))
            settled = np.isfinite(cum)
            assert np.array_equal(cum[settled], ref_cum[settled])
            assert np.array_equal(tb[settled], ref_tb[settled])
            if np.isfinite(ref_cum[target]):
                assert settled[target]
                c = int(target)
                while tb[c] >= 0:  # the traceback runs over settled cells only
                    c -= int(step[tb[c]])
                    assert settled[c]
            elif not field.complete:
                raise AssertionError("an unreachable target must finish the field")
        field.settle()
        assert field.complete
        assert cum.tobytes() == ref_cum.tobytes() and np.array_equal(tb, ref_tb)


def test_field_derived_from_a_checkpoint_equals_the_full_run() -> None:
    """A field on the static grid combined with a window, started from the static field's
    checkpoint before the first pop that reads a changed cost, equals a fresh run on the
    combined grid (cost and predecessor of every cell); also when the static field is only
    partly settled, when the window covers the goal, and when it changes nothing."""
    arena = load_arena("sim_maze")
    cm = StaticCostmap.from_map(arena.static_map)
    rng = np.random.default_rng(8)
    gp = GlobalPlanner(cm)
    moves = global_planner._MOVES
    derived_from_checkpoint = 0
    for gx, gy in _free_points(gp, rng, 3):
        gp.overlay(None, recompute=False)
        assert gp.set_goal(gx, gy)
        base = gp._field
        assert base is not None and base.checkpoints is not None
        for sx, sy in _free_points(gp, rng, 8):
            base.settle(gp._cell(sx, sy)[0] * gp.grid.shape[1] + gp._cell(sx, sy)[1])
            n = int(rng.integers(20, 170))
            ix = round((sx - cm.origin_x) / cm.resolution) - n // 2
            iy = round((sy - cm.origin_y) / cm.resolution) - n // 2
            data = cm.data[max(iy, 0):iy + n, max(ix, 0):ix + n].copy()
            blob = rng.random(data.shape) < 0.02
            data[blob] = rng.choice(np.array([120, 253, 254], dtype=np.uint8), int(blob.sum()))
            window = Costmap(data, cm.resolution, cm.origin_x + max(ix, 0) * cm.resolution,
                             cm.origin_y + max(iy, 0) * cm.resolution)
            gp.overlay(window, recompute=False)
            rc = gp._cell(gx, gy)
            if not np.isfinite(gp.traversal[rc]):
                continue
            code = rc[0] * gp.grid.shape[1] + rc[1]
            field = base.derived(gp.traversal, code)
            derived_from_checkpoint += field.start_pop > 0
            field.settle()
            ref_cum, ref_tb = planner_kernels.dijkstra(gp.traversal, code, *moves)
            assert field.potential.tobytes() == ref_cum.tobytes()
            assert np.array_equal(field.tb, ref_tb)
            gp.overlay(None, recompute=False)
    assert derived_from_checkpoint > 5


def test_traversal_table_equals_the_formula() -> None:
    rng = np.random.default_rng(2)
    for allow_unknown in (False, True):
        gp = GlobalPlanner(StaticCostmap.from_map(box_map(1.0, 1.0, [])),
                           global_planner.GlobalPlannerConfig(allow_unknown=allow_unknown))
        grid = rng.integers(0, 256, (50, 70)).astype(np.uint8)
        grid[0, :] = np.arange(70).astype(np.uint8) + 200
        assert gp._traversal(grid).tobytes() == gp._traversal_numpy(grid).tobytes()


def test_compiled_overlay_equals_numpy() -> None:
    """Windows on, across and off the map edges (negative offsets: floor division)."""
    arena = load_arena("sim_maze")
    cm = StaticCostmap.from_map(arena.static_map)
    gp = GlobalPlanner(cm)
    rng = np.random.default_rng(9)
    for _ in range(60):
        n = int(rng.integers(1, 170))
        ix, iy = (int(v) for v in rng.integers(-200, 520, 2))
        window = Costmap(rng.integers(0, 256, (n, n + int(rng.integers(0, 3)))).astype(np.uint8),
                         cm.resolution, cm.origin_x + ix * cm.resolution,
                         cm.origin_y + iy * cm.resolution)
        gp.overlay(window, recompute=False)
        assert np.array_equal(gp.grid, gp._overlay_numpy(window))
        assert np.array_equal(gp.traversal, gp._traversal(gp._overlay_numpy(window)))


def test_navigator_path_tests_equal_numpy() -> None:
    """The compiled path-blocked and deviation tests of the Navigator equal their numpy forms
    along a driven route, at the robot's pose and around it, with obstacles marked on the
    local window (so that both answers occur)."""
    from ocu_server.nav.costmap import INSCRIBED, LETHAL
    from ocu_server.trial import Trial, TrialConfig
    from ocu_server.trial.runner import make_operator

    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy", switcher="none", max_time_s=25.0), seed=0)
    op = make_operator("waypoints", arena, 0)
    rng = np.random.default_rng(6)
    nav = trial.autonomy
    answers = {True: 0, False: 0}
    events: list = []  # type: ignore[type-arg]
    while not trial.ended:
        events = trial.step(op.act(trial.snapshot(), events))
        if trial.tick % 6 or nav.path is None or nav.local is None:
            continue
        cm = nav.local.costmap
        saved = cm.data.copy()
        marks = rng.random(cm.data.shape) < 0.002
        cm.data[marks] = rng.choice(np.array([INSCRIBED, LETHAL, 100], dtype=np.uint8),
                                    int(marks.sum()))
        for _ in range(4):
            p = trial.body.state.pose
            pose = Pose2D(p.x + float(rng.normal(0, 0.3)), p.y + float(rng.normal(0, 0.3)),
                          p.theta)
            nav._blocked_t = -math.inf
            got = nav._path_blocked(trial.t, pose)
            assert got == nav._path_blocked_numpy(pose)
            answers[got] += 1
            d2 = (nav.path[:, 0] - pose.x) ** 2 + (nav.path[:, 1] - pose.y) ** 2
            dev = float(rng.choice([0.05, 0.2, float(np.sqrt(d2.min()))]))
            nav.config.replan_min_deviation = dev
            assert nav._deviated(pose) == bool(d2.min() > dev * dev)
        nav.config.replan_min_deviation = 0.0
        cm.data[...] = saved
    assert answers[True] > 20 and answers[False] > 20


def test_reused_buffers_give_the_plans_of_a_fresh_planner() -> None:
    """A planner cycling through goals and obstacle windows (its lazy fields released, their
    arrays re-used, fields derived from checkpoints) plans exactly as a new planner would."""
    arena = load_arena("sim_maze")
    cm = StaticCostmap.from_map(arena.static_map)
    gp = GlobalPlanner(cm)
    rng = np.random.default_rng(11)
    goals = _free_points(gp, rng, 3)
    starts = _free_points(gp, rng, 30)
    n = 0
    for i, (sx, sy) in enumerate(starts):
        gx, gy = goals[(i // 3) % len(goals)]  # each goal: static grid, then 2 windows
        window = None
        if i % 3:
            k = int(rng.integers(40, 160))
            ix = round((sx - cm.origin_x) / cm.resolution) - k // 2
            iy = round((sy - cm.origin_y) / cm.resolution) - k // 2
            data = cm.data[max(iy, 0):iy + k, max(ix, 0):ix + k].copy()
            blob = rng.random(data.shape) < 0.01
            data[blob] = 254
            window = Costmap(data, cm.resolution, cm.origin_x + max(ix, 0) * cm.resolution,
                             cm.origin_y + max(iy, 0) * cm.resolution)
        gp.overlay(window, recompute=False)
        ok = gp.set_goal(gx, gy)
        fresh = GlobalPlanner(cm)
        fresh.overlay(window, recompute=False)
        assert ok == fresh.set_goal(gx, gy)
        if ok:
            a, b = gp.plan(sx, sy), fresh.plan(sx, sy)
            assert (a is None) == (b is None)
            if a is not None and b is not None:
                assert a.tobytes() == b.tobytes()
                n += 1
    assert n > 15


def test_compiled_resample_equals_numpy() -> None:
    """``planner_kernels.resample`` (the plan's arc-length sampling) against the numpy form:
    random polylines with repeated points and zero-length segments, and sim_maze plans with
    every extraction cross-checked (``_CHECK``)."""
    arena = load_arena("sim_maze")
    gp = GlobalPlanner(StaticCostmap.from_map(arena.static_map))
    rng = np.random.default_rng(8)
    for it in range(3000):
        m = int(rng.integers(2, 60))
        poly = np.cumsum(rng.normal(0.0, 1.0, (m, 2))
                         * rng.choice([1e-9, 0.01, 0.3, 3.0]), axis=0) + rng.uniform(-20, 20, 2)
        if it % 3 == 0:
            poly[rng.integers(0, m, m // 3)] = poly[0]
        if it % 5 == 0:
            poly[1:] = poly[:-1].copy()
        got = planner_kernels.resample(np.ascontiguousarray(poly), gp.resolution)
        assert got.tobytes() == gp._resample_numpy(poly).tobytes()
    old = global_planner._CHECK
    global_planner._CHECK = True
    try:
        n = 0
        for gx, gy in _free_points(gp, rng, 3):
            assert gp.set_goal(gx, gy)
            for sx, sy in _free_points(gp, rng, 20):
                n += gp.plan(sx, sy) is not None
        assert n > 30
    finally:
        global_planner._CHECK = old
