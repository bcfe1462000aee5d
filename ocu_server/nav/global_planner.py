"""navfn-like global planner: a cost-to-go field from the goal, path extraction from any start.

The potential is computed once per goal with ``skimage.graph.MCP_Geometric``'s algorithm
(Dijkstra on the 8-connected grid, edge cost = mean cell cost x step length) from the goal cell,
compiled (``planner_kernels.dijkstra``, bit-identical to skimage, which stays the reference);
a path from any start is then a cheap traceback, so callers may re-extract it every control tick.

Traversal cost per cell as in navfn: ``neutral_cost + cost_factor * c`` for costmap cost
``c < 253``, normalised by ``neutral_cost`` (so free space costs 1 per cell); inscribed (253),
lethal (254) and unknown (255, unless ``allow_unknown``) cells are impassable.

Planning runs on a grid of ``plan_resolution`` (default 0.05 m): the 0.025 m costmap is
max-pooled (conservative) 2 x 2, because Dijkstra over the full 0.025 m grid of an 11 x 13.5 m
arena costs ~55 ms on this machine against ~12 ms at 0.05 m.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from skimage.graph import MCP_Geometric

from ocu_server.nav import planner_kernels
from ocu_server.nav.costmap import INSCRIBED, LETHAL, NO_INFORMATION, Costmap

F64Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

FIELD_CACHE = 4
"""Cost-to-go fields kept per planner, by (goal cell, planning grid): the field is a pure
function of them, so :meth:`GlobalPlanner.set_goal` re-uses it instead of re-running Dijkstra
(an obstacle re-plan falling back to the static map, the same local obstacles seen again)."""

PARTIAL_CACHE = 2
"""Of those, at most this many unfinished (lazily computed) fields, the most recent."""

OVERLAY_CACHE = 2
"""Fields on the static grid combined with a window kept (their grids rarely repeat)."""

def _moves() -> tuple[IntArray, IntArray, F64Array]:
    """skimage MCP's 8-connected moves (row, col offsets, in its order) and their lengths."""
    offsets = np.asarray(MCP_Geometric(np.ones((3, 3)), fully_connected=True).offsets,
                         dtype=np.intp)
    length = np.sqrt(np.sum((np.ones(2) * offsets) ** 2, axis=1)).astype(np.float64)
    return (np.ascontiguousarray(offsets[:, 0]), np.ascontiguousarray(offsets[:, 1]),
            np.ascontiguousarray(length))


_MOVES = _moves()


_State = tuple[F64Array, IntArray, IntArray, F64Array, IntArray, IntArray, F64Array, IntArray]
"""(cum, tb, pop_step, val, ref, cross, tree, st): see :func:`planner_kernels.dijkstra_start`."""

CHECKPOINT_POPS = 1024
"""Pops between two checkpoints of a field on the static grid (see :class:`_Field`)."""


class _Buffers:
    """Re-used arrays of the lazy fields of one planner (``n`` cells): a field's queue
    (``val``, ``ref``, ``cross``, ``tree``) comes back when it is complete, its predecessors
    and pop steps when it leaves the cache. Allocating them afresh (~4 MB per field) cost
    ~1 ms per obstacle re-plan in first-touch page faults. ``cum`` (the potential, which
    callers may keep) is always new."""

    KEEP = 1

    def __init__(self, n: int) -> None:
        self.n = n
        self._queues: list[tuple[F64Array, IntArray, IntArray, F64Array]] = []
        self._results: list[tuple[IntArray, IntArray]] = []

    def state(self, n: int) -> _State:
        """A fresh state for ``n`` cells as :func:`planner_kernels.dijkstra_init` takes it."""
        if n != self.n:  # (a grid of another size: tests)
            self.n, self._queues, self._results = n, [], []
        cum = np.full(n, np.inf)
        if self._results:
            tb, pop = self._results.pop()
            tb.setflags(write=True)
            tb.fill(-2)
            pop.fill(planner_kernels.NOT_POPPED)
        else:
            tb = np.full(n, -2, dtype=np.intp)
            pop = np.full(n, planner_kernels.NOT_POPPED, dtype=np.intp)
        if self._queues:
            val, ref, cross, tree = self._queues.pop()
        else:
            val, ref = np.empty(n), np.empty(n, dtype=np.intp)
            cross = np.full(n, -1, dtype=np.intp)
            tree = np.empty(2 * planner_kernels.max_cap(n))
        return cum, tb, pop, val, ref, cross, tree, np.zeros(3, dtype=np.intp)

    def give_queue(self, val: F64Array, ref: IntArray, cross: IntArray, tree: F64Array,
                   count: int) -> None:
        cross[ref[:count]] = -1  # the cells still queued (none once complete)
        if len(self._queues) < self.KEEP:
            self._queues.append((val, ref, cross, tree))

    def give_results(self, tb: IntArray, pop: IntArray) -> None:
        if len(self._results) < self.KEEP:
            self._results.append((tb, pop))


class _Field:
    """A cost-to-go field computed lazily: Dijkstra from the goal runs only until the cells
    asked for are settled (:meth:`settle`), and resumes from there on the next request
    (:func:`planner_kernels.dijkstra_resume`); the settled cells hold exactly what one full run
    gives them. ``potential`` (2-D view) and ``tb`` are being filled until it is complete.

    A field on the static grid (``checkpoints``) records, every ``CHECKPOINT_POPS`` pops, its
    queue (a few hundred slots) and the pop at which each cell was settled (``pop_step``). A
    field on the static grid combined with a local window (:meth:`derived`) starts from the
    last checkpoint before the first pop that reads a changed cell's cost: up to there the two
    runs make exactly the same pops (the algorithm reads nothing else), so it skips the part
    of Dijkstra that is the same on both grids (the cells nearer the goal than the window)."""

    __slots__ = ("_buffers", "_trav", "_work", "checkpoints", "pop_step", "potential",
                 "start_pop", "tb")

    def __init__(self, traversal: F64Array, goal: int, checkpoints: bool, buffers: _Buffers,
                 restore_from: tuple[_Field, tuple[int, int, F64Array, IntArray, IntArray]]
                 | None = None) -> None:
        h, w = traversal.shape
        self._trav = np.ascontiguousarray(traversal)
        self._buffers = buffers
        cum, tb, pop_step, val, ref, cross, tree, st = buffers.state(h * w)
        if restore_from is None:
            planner_kernels.dijkstra_init(tb, val, ref, cross, tree, st, goal)
        else:
            base, (k, cap, qval, qref, qtb) = restore_from
            planner_kernels.dijkstra_restore(cum, tb, pop_step, val, ref, cross, tree, st,
                                             base.potential.reshape(-1), base.tb,
                                             base.pop_step, k, cap, qval, qref, qtb)
        self.potential: F64Array = cum.reshape(h, w)
        self.tb: IntArray = tb
        self.pop_step: IntArray = pop_step
        self._work: tuple[F64Array, IntArray, IntArray, F64Array, IntArray] | None = (
            val, ref, cross, tree, st)
        self.start_pop = int(st[2])
        """Pops this field's own run did not make (taken over from a checkpoint)."""
        self.checkpoints: list[tuple[int, int, F64Array, IntArray, IntArray]] | None = (
            [] if checkpoints else None)

    @property
    def complete(self) -> bool:
        return self._work is None

    def release(self) -> None:
        """The field leaves its planner's cache: its arrays (not ``potential``) are re-used."""
        work = self._work
        if work is not None:
            val, ref, cross, tree, st = work
            self._buffers.give_queue(val, ref, cross, tree, int(st[1]))
            self._work = None
        self._buffers.give_results(self.tb, self.pop_step)

    def settle(self, code: int = -1) -> None:
        """Run until flat cell ``code`` is settled (or unreachable); -1: the whole field."""
        work = self._work
        if work is None or (code >= 0 and self.potential.flat[code] != np.inf):
            return
        val, ref, cross, tree, st = work
        cum = self.potential.reshape(-1)
        cps = self.checkpoints
        while True:
            stop = -1 if cps is None else (int(st[2]) // CHECKPOINT_POPS + 1) * CHECKPOINT_POPS
            done = planner_kernels.dijkstra_resume(
                self._trav, _MOVES[0], _MOVES[1], _MOVES[2], cum, self.tb, self.pop_step, val,
                ref, cross, tree, st, code, stop)
            if done:
                self._work = None  # complete: the queue goes back to the planner
                self._buffers.give_queue(val, ref, cross, tree, 0)
                self.potential.setflags(write=False)
                self.tb.setflags(write=False)
                return
            if cps is not None and int(st[2]) == stop:
                count = int(st[1])
                q = ref[:count].copy()
                cps.append((stop, int(st[0]), val[:count].copy(), q, self.tb[q]))
            if code >= 0 and cum[code] != np.inf:
                return

    def derived(self, traversal: F64Array, goal: int) -> _Field:
        """The field of the same goal on ``traversal`` (this field's costs changed at some
        cells), started from this field's last checkpoint before the first pop that reads a
        changed cost."""
        assert self.checkpoints is not None
        h, w = traversal.shape
        changed = np.flatnonzero(traversal.ravel() != self._trav.ravel())
        first = planner_kernels.first_read(changed, self.pop_step, h, w)
        cp = None
        for c in self.checkpoints:
            if c[0] > first:
                break
            cp = c
        return _Field(traversal, goal, False, self._buffers,
                      None if cp is None else (self, cp))


_CHECK = False  # tests: cross-check the compiled shortcuts against the numpy reference


class GlobalPlannerConfig(BaseModel):
    """navfn-like parameters."""

    model_config = ConfigDict(extra="forbid")

    plan_resolution: float | None = Field(
        0.05, gt=0.0, le=1.0, description="planning grid cell (m); None = costmap resolution")
    neutral_cost: float = Field(50.0, gt=0.0, description="navfn COST_NEUTRAL")
    cost_factor: float = Field(0.8, ge=0.0, description="navfn COST_FACTOR")
    allow_unknown: bool = Field(False, description="unknown cells passable (at the max cost)")
    goal_tolerance: float = Field(
        0.0, ge=0.0, le=2.0, description="m; a goal in an obstacle moves to the nearest free "
        "cell within this distance (navfn default_tolerance)")
    start_escape_radius: float = Field(
        0.5, ge=0.0, le=2.0, description="m; a start inside the inscribed zone (not lethal) "
        "joins the path at the nearest reachable cell within this distance")
    shortcut: bool = Field(True, description="straighten the grid path (cost-constrained)")
    shortcut_lookahead: int = Field(
        200, ge=2, le=2000, description="planning cells a straight shortcut may span")
    reuse_after: int = Field(
        40, ge=0, description="re-extraction re-shortcuts this many cells past the junction "
        "with the previous path before re-using it")


class GlobalPlanner:
    """Potential-field planner on a :class:`Costmap` (world frame, m)."""

    def __init__(self, costmap: Costmap, config: GlobalPlannerConfig | None = None) -> None:
        self.config = config or GlobalPlannerConfig()
        self.costmap = costmap
        cfg = self.config
        res = cfg.plan_resolution or costmap.resolution
        f = max(1, round(res / costmap.resolution))
        self.factor = f
        self.resolution = costmap.resolution * f
        data = costmap.data
        if f > 1:
            h, w = math.ceil(costmap.height / f), math.ceil(costmap.width / f)
            pad = np.full((h * f, w * f), NO_INFORMATION, dtype=np.uint8)
            pad[:costmap.height, :costmap.width] = data
            # Max-pool: a planning cell is as bad as its worst fine cell (255 counts as worst).
            data = pad.reshape(h, f, w, f).max(axis=(1, 3))
        self.base_grid = data
        self.grid = data
        self.origin_x, self.origin_y = costmap.origin_x, costmap.origin_y
        # navfn cost of each of the 256 cell values (the same formula element by element)
        self._trav_table = self._traversal_numpy(np.arange(256, dtype=np.uint8))
        self.traversal = self._traversal(data)
        self._potential: F64Array | None = None
        self._field: _Field | None = None
        self._buffers = _Buffers(data.size)
        self._base_bytes = self.base_grid.tobytes()
        # fields on the static grid (by goal cell) and on the static grid combined with a
        # window (by goal cell and grid), each most recently used last
        self._base_fields: dict[tuple[int, int], _Field] = {}
        self._fields: dict[tuple[tuple[int, int], bytes], _Field] = {}
        self.field_computations = 0
        """Dijkstra runs so far (the rest of the set_goal calls re-used a cached field)."""
        self._cache: tuple[F64Array, IntArray, IntArray] | None = None
        self._tb: IntArray = np.empty(0, dtype=np.intp)
        self._tb_step: IntArray = np.ascontiguousarray(
            _MOVES[0] * self.grid.shape[1] + _MOVES[1])
        self._trace_codes: IntArray = np.empty(0, dtype=np.intp)
        self._trace_pos: IntArray = np.empty(0, dtype=np.intp)
        self._junction = -1
        self._prev_codes: IntArray = self._trace_codes
        self._offsets = self._shortcut_offsets(self.config.shortcut_lookahead)
        self.goal: tuple[float, float] | None = None
        self._goal_cell: tuple[int, int] | None = None
        self.reason = "no goal"

    def _traversal(self, grid: npt.NDArray[np.uint8]) -> F64Array:
        """navfn cell costs (free = 1) of a planning grid; inf = impassable: a look-up of
        each cell's value in the table of :meth:`_traversal_numpy` (the same per-cell
        arithmetic, so the same bits; ~10x faster on the 291 x 235 planning grid)."""
        out: F64Array = self._trav_table.take(grid)
        if _CHECK:
            assert out.tobytes() == self._traversal_numpy(grid).tobytes()
        return out

    def _traversal_numpy(self, grid: npt.NDArray[np.uint8]) -> F64Array:
        """The reference of :meth:`_traversal`: the navfn formula on the whole grid."""
        cfg = self.config
        trav = 1.0 + cfg.cost_factor * grid.astype(np.float64) / cfg.neutral_cost
        blocked = grid >= INSCRIBED
        if cfg.allow_unknown:
            blocked &= grid != NO_INFORMATION
            trav[grid == NO_INFORMATION] = 1.0 + cfg.cost_factor * 252.0 / cfg.neutral_cost
        trav[blocked] = np.inf
        return trav

    def overlay(self, window: Costmap | None, recompute: bool = True) -> bool:
        """Plan on the static costmap combined (cell-wise max) with ``window`` (e.g. the local
        costmap, on the same cell grid), or on the static costmap alone (None); recomputes the
        potential of the current goal if ``recompute``. Returns :meth:`set_goal`'s result
        (True if there is nothing to recompute)."""
        if window is None and self.grid is self.base_grid:
            return True
        grid = self.base_grid
        if window is not None:
            grid = grid.copy()
            res = self.costmap.resolution
            f = self.factor
            ox = round((window.origin_x - self.origin_x) / res)
            oy = round((window.origin_y - self.origin_y) / res)
            planner_kernels.overlay_max(grid, np.ascontiguousarray(window.data), ox, oy, f)
            if _CHECK:
                assert np.array_equal(grid, self._overlay_numpy(window))
        self.grid = grid
        self.traversal = self._traversal(grid)
        if self.goal is None or not recompute:
            return True
        return self.set_goal(*self.goal)

    def _overlay_numpy(self, window: Costmap) -> npt.NDArray[np.uint8]:
        """The numpy reference of the combination in :meth:`overlay` (cell-wise max of the
        static planning grid and the max-pooled window)."""
        grid = self.base_grid.copy()
        res = self.costmap.resolution
        f = self.factor
        ox = round((window.origin_x - self.origin_x) / res)
        oy = round((window.origin_y - self.origin_y) / res)
        idx = np.indices(window.data.shape)
        gx: IntArray = (idx[1] + ox) // f
        gy: IntArray = (idx[0] + oy) // f
        ok = (gx >= 0) & (gx < grid.shape[1]) & (gy >= 0) & (gy < grid.shape[0])
        np.maximum.at(grid, (gy[ok], gx[ok]), window.data[ok])
        return grid

    # -- coordinates --------------------------------------------------------------------
    def _cell(self, x: float, y: float) -> tuple[int, int]:
        """(row, col) of a world point (m) on the planning grid."""
        return (math.floor((y - self.origin_y) / self.resolution),
                math.floor((x - self.origin_x) / self.resolution))

    def _inside(self, rc: tuple[int, int]) -> bool:
        h, w = self.grid.shape
        return bool(0 <= rc[0] < h and 0 <= rc[1] < w)

    def _nearest(self, rc: tuple[int, int], mask: npt.NDArray[np.bool_], radius: float
                 ) -> tuple[int, int] | None:
        """Nearest cell of ``mask`` within ``radius`` (m) of ``rc``, or None."""
        k = math.ceil(radius / self.resolution)
        r0, c0 = max(rc[0] - k, 0), max(rc[1] - k, 0)
        sub = mask[r0:rc[0] + k + 1, c0:rc[1] + k + 1]
        if k == 0 or not sub.any():
            return None
        rr, cc = np.nonzero(sub)
        d2 = (rr + r0 - rc[0]) ** 2 + (cc + c0 - rc[1]) ** 2
        i = int(np.argmin(d2))
        if d2[i] * self.resolution ** 2 > radius ** 2 + 1e-12:
            return None
        return int(rr[i] + r0), int(cc[i] + c0)

    # -- planning -----------------------------------------------------------------------
    def set_goal(self, x: float, y: float) -> bool:
        """Compute the cost-to-go field to goal (x, y) (m). False (see :attr:`reason`) if the
        goal is off the map or in an obstacle."""
        self._potential, self.goal, self._goal_cell = None, None, None
        self._field = None
        self._cache = None
        self._trace_codes, self._junction = np.empty(0, dtype=np.intp), -1
        rc = self._cell(x, y)
        if not self._inside(rc):
            self.reason = "goal outside the map"
            return False
        if not np.isfinite(self.traversal[rc]):
            alt = self._nearest(rc, np.isfinite(self.traversal), self.config.goal_tolerance)
            if alt is None:
                self.reason = ("goal in an obstacle" if self.grid[rc] >= INSCRIBED
                               and self.grid[rc] != NO_INFORMATION else "goal in unknown space")
                return False
            rc = alt
        grid_bytes = self._base_bytes if self.grid is self.base_grid else self.grid.tobytes()
        on_base = grid_bytes == self._base_bytes
        cache: dict[object, _Field] = (self._base_fields if on_base  # type: ignore[assignment]
                                       else self._fields)
        key: object = rc if on_base else (rc, grid_bytes)
        field = cache.pop(key, None)
        if field is None:
            field = self._dijkstra(rc, on_base)
            self.field_computations += 1
        cache[key] = field  # most recently used last
        while len(cache) > (FIELD_CACHE if on_base else OVERLAY_CACHE):
            cache.pop(next(iter(cache))).release()
        partial = [k for k, f in cache.items() if not f.complete]
        for k in partial[:-PARTIAL_CACHE]:  # an unfinished field holds its queue (~5 MB)
            cache.pop(k).release()
        self._field = field
        self._potential, self._tb = field.potential, field.tb
        self._trace_pos = np.full(self._tb.shape[0], -1, dtype=np.intp)
        self.goal, self._goal_cell = (x, y), rc
        self.reason = "ok"
        return True

    def _dijkstra(self, rc: tuple[int, int], on_base: bool) -> _Field:
        """The cost-to-go field (potential; predecessor move index per flat cell: -1 at the
        goal, -2 unreached) to goal cell ``rc`` on the current traversal costs: skimage's
        ``MCP_Geometric`` (8-connected) computation, compiled and lazy (:class:`_Field`: it
        settles only the cells asked for; bit-identical to :meth:`_dijkstra_skimage` there).
        On an overlay it starts from the static grid's field of the same goal cell if there
        is one (:meth:`_Field.derived`)."""
        code = rc[0] * self.grid.shape[1] + rc[1]
        base = None if on_base else self._base_fields.get(rc)
        field = (base.derived(self.traversal, code) if base is not None
                 else _Field(self.traversal, code, on_base, self._buffers))
        if _CHECK:
            field.settle()
            ref_pot, ref_tb = self._dijkstra_skimage(rc)
            assert ref_pot.tobytes() == field.potential.tobytes()
            assert np.array_equal(ref_tb, field.tb)
        return field

    def _dijkstra_skimage(self, rc: tuple[int, int]) -> tuple[F64Array, IntArray]:
        """The reference of :meth:`_dijkstra`: ``skimage.graph.MCP_Geometric``."""
        mcp = MCP_Geometric(self.traversal, fully_connected=True)
        cum, tb = mcp.find_costs([rc])
        potential = np.asarray(cum, dtype=np.float64)
        tb_flat = np.ascontiguousarray(np.asarray(tb).ravel(), dtype=np.intp)
        return potential, tb_flat

    @property
    def potential(self) -> F64Array | None:
        """Cost-to-go (planning-grid cells of free-space cost) per cell; inf = unreachable
        (the whole field: completes a lazily computed one)."""
        if self._field is not None:
            self._field.settle()
        return self._potential

    def reachable(self, x: float, y: float) -> bool:
        """Whether a path exists from (x, y) (m) to the current goal."""
        return bool(self._start_cell(x, y) is not None)

    def _start_cell(self, x: float, y: float) -> tuple[int, int] | None:
        if self._potential is None:
            self.reason = "no goal"
            return None
        rc = self._cell(x, y)
        if not self._inside(rc):
            self.reason = "start outside the map"
            return None
        if self._field is not None:
            self._field.settle(rc[0] * self.grid.shape[1] + rc[1])
        if np.isfinite(self._potential[rc]):
            return rc
        if self.grid[rc] == LETHAL:
            self.reason = "start in an obstacle"
            return None
        pot = self.potential  # the whole field (the start is unreachable: it is complete)
        assert pot is not None
        alt = self._nearest(rc, np.isfinite(pot), self.config.start_escape_radius)
        if alt is None:
            self.reason = "no path from the start to the goal"
        return alt

    def plan(self, x: float, y: float) -> F64Array | None:
        """Path (N, 2) world frame (m) from (x, y) to the goal, or None (see :attr:`reason`)."""
        rc = self._start_cell(x, y)
        if rc is None or self._potential is None or self.goal is None:
            return None
        codes = self._traceback(rc)  # start -> goal
        w = self.grid.shape[1]
        cells = np.column_stack([codes // w, codes % w])
        pts = np.empty((cells.shape[0] + 2, 2))
        pts[1:-1, 0] = self.origin_x + (cells[:, 1] + 0.5) * self.resolution
        pts[1:-1, 1] = self.origin_y + (cells[:, 0] + 0.5) * self.resolution
        pts[0] = (x, y)
        pts[-1] = self.goal
        self.reason = "ok"
        if not self.config.shortcut:
            return pts
        pts, codes, anchors = self._incremental(pts, codes)
        self._cache = (pts, codes, anchors)
        poly = pts[anchors]
        if poly.shape[0] < 2 or not np.isfinite(poly).all():
            return self._resample_numpy(poly)
        # compiled (:func:`planner_kernels.resample`), the bits of ``_resample_numpy``
        out: F64Array = planner_kernels.resample(np.ascontiguousarray(poly), self.resolution)
        if _CHECK:
            assert out.tobytes() == self._resample_numpy(poly).tobytes()
        return out

    def _resample_numpy(self, poly: F64Array) -> F64Array:
        """The straightened polyline (M, 2) sampled every cell size of arc length, its end
        included (the numpy reference of :func:`planner_kernels.resample`)."""
        seg_len = np.hypot(*np.diff(poly, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg_len)])
        q = np.append(np.arange(0.0, s[-1], self.resolution), s[-1])
        return np.column_stack([np.interp(q, s, poly[:, 0]), np.interp(q, s, poly[:, 1])])

    def _traceback(self, rc: tuple[int, int]) -> IntArray:
        """Flat cell codes (row * width + col) of the Dijkstra path from cell ``rc`` to the goal,
        as ``MCP.traceback`` (reversed). Follows the predecessors only until it meets the
        previous traceback (from there on the two coincide), so re-extracting is O(new cells).
        Hand-written (compiled: :func:`planner_kernels.traceback`): skimage's traceback always
        walks the whole path."""
        code = rc[0] * self.grid.shape[1] + rc[1]
        self._prev_codes = self._trace_codes
        codes, self._junction = planner_kernels.traceback(
            self._tb, self._tb_step, code, self._trace_codes, self._trace_pos)
        self._trace_codes = codes
        return codes

    def _incremental(self, pts: F64Array, codes: IntArray
                     ) -> tuple[F64Array, IntArray, IntArray]:
        """(points, cell codes, shortcut anchors) of a new traceback, re-using the previous
        plan beyond the point where the new traceback joins it (tracebacks towards one goal
        coincide once they meet), so re-extracting every tick stays cheap."""
        if self._cache is not None and codes.size:
            old_pts, old_codes, old_anchors = self._cache
            k_new, k_old = self._join(codes, old_codes)
            if k_new >= 0:
                # re-shortcut up to the second old anchor at least ``reuse_after`` cells past
                # the junction: nearer ones were chosen from the old start
                a_pos = min(int(np.searchsorted(old_anchors, k_old + 1
                                                + self.config.reuse_after)) + 1,
                            old_anchors.size - 1)
                a = int(old_anchors[a_pos])
                prefix = np.vstack([pts[:k_new + 1], old_pts[k_old + 1:a + 1]])
                head = self._shortcut_anchors(prefix)
                tail = old_anchors[a_pos + 1:] + (prefix.shape[0] - (a + 1))
                full = np.vstack([prefix, old_pts[a + 1:]])
                # (equal to codes when the traceback stopped at the junction: keep that array,
                # so the next _join finds it as the previous traceback)
                full_codes = (codes if old_codes is self._prev_codes else
                              np.concatenate([codes[:k_new], old_codes[k_old:]]))
                if _CHECK:
                    assert np.array_equal(full_codes, np.concatenate([codes[:k_new],
                                                                      old_codes[k_old:]]))
                return full, full_codes, np.concatenate([head, tail]).astype(np.intp)
        return pts, codes, self._shortcut_anchors(pts)

    def _join(self, codes: IntArray, old_codes: IntArray) -> tuple[int, int]:
        """(index in ``codes``, index in ``old_codes``) of the first cell of ``codes`` on the
        previous path, or (-1, -1). The traceback already found it when ``old_codes`` is the
        previous traceback (always, as plan() keeps them in step): the junction it stopped at
        (tracebacks towards one goal coincide once they meet, so no earlier cell is shared)."""
        if self._junction >= 0 and self._prev_codes is old_codes:
            # codes = walked + old[j + 1:] with the junction walked[-1] = old[j]
            return self._junction, old_codes.shape[0] - codes.shape[0] + self._junction
        joined = np.isin(codes, old_codes)
        if not joined.any():
            return -1, -1
        k_new = int(np.argmax(joined))
        return k_new, int(np.nonzero(old_codes == codes[k_new])[0][0])

    def _grid_cost(self, x: F64Array, y: F64Array) -> F64Array:
        """Planning-grid costs (static + any overlay) at world points; 255 off the grid."""
        ix = np.floor((x - self.origin_x) / self.resolution).astype(np.intp)
        iy = np.floor((y - self.origin_y) / self.resolution).astype(np.intp)
        h, w = self.grid.shape
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        flat = iy * w + ix
        inside = bool(ok.all())
        if not inside:
            flat[~ok] = 0
        out: F64Array = self.grid.ravel().take(flat).astype(np.float64)
        if not inside:
            out[~ok] = float(NO_INFORMATION)
        return out

    @staticmethod
    def _shortcut_offsets(look: int) -> IntArray:
        """Candidate run ends of the straightening: every point up to 20 ahead, then every 4th
        (greedy takes the farthest admissible one)."""
        offsets: IntArray = np.unique(np.concatenate([np.arange(1, min(20, look) + 1),
                                                      np.arange(24, look + 1, 4)]))
        return np.ascontiguousarray(offsets, dtype=np.intp)

    def _shortcut_anchors(self, pts: F64Array) -> IntArray:
        """Remove the 8-connected grid's zig-zags: greedily replace runs of path points by a
        straight segment whose highest cost does not exceed the highest cost of the run it
        replaces (so the path never moves closer to obstacles than the Dijkstra path).
        Returns the indices of the kept points (first and last included). Hand-written: no
        library string-pulls a path under a cost constraint. Compiled
        (:func:`planner_kernels.shortcut_anchors`), bit-identical to the numpy reference
        :meth:`_shortcut_anchors_numpy`."""
        anchors: IntArray = planner_kernels.shortcut_anchors(
            np.ascontiguousarray(pts, dtype=np.float64), self.grid, self.origin_x,
            self.origin_y, self.resolution, self._offsets, 0.7 * self.resolution)
        if _CHECK:
            assert np.array_equal(anchors, self._shortcut_anchors_numpy(pts))
        return anchors

    def _shortcut_anchors_numpy(self, pts: F64Array) -> IntArray:
        """The numpy reference of :meth:`_shortcut_anchors` (each anchor tests all its
        look-ahead segments at once)."""
        n = pts.shape[0]
        if n <= 2:
            return np.arange(n, dtype=np.intp)
        pc = self._grid_cost(pts[:, 0], pts[:, 1])
        if pc[0] >= INSCRIBED:  # a start in the inscribed zone
            pc[0] = pc[1]
        look = self.config.shortcut_lookahead
        # Candidate run ends: every point up to 20 ahead, then every 4th (greedy takes the
        # farthest admissible one).
        offsets = np.unique(np.concatenate([np.arange(1, min(20, look) + 1),
                                            np.arange(24, look + 1, 4)]))
        spacing = 0.7 * self.resolution
        anchors = [0]
        i = 0
        while i < n - 1:
            js = np.unique(np.minimum(i + offsets, n - 1))
            longest = float(np.max(np.hypot(pts[js, 0] - pts[i, 0], pts[js, 1] - pts[i, 1])))
            t = np.linspace(0.0, 1.0, max(2, math.ceil(longest / spacing) + 1))
            sx = pts[i, 0] + t[None, :] * (pts[js, 0] - pts[i, 0])[:, None]
            sy = pts[i, 1] + t[None, :] * (pts[js, 1] - pts[i, 1])[:, None]
            seg = self._grid_cost(sx, sy)
            seg[:, 0] = pc[i]
            seg_max = seg.max(axis=1)
            run_max = np.maximum.accumulate(pc[i:js[-1] + 1])[js - i]
            ok = (seg_max <= run_max) & (seg_max < INSCRIBED)
            ok[0] = True
            j = int(js[np.nonzero(ok)[0][-1]])
            anchors.append(j)
            i = j
        return np.asarray(anchors, dtype=np.intp)
