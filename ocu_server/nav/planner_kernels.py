"""Compiled (numba) inner loops of the global planner: traceback and path straightening.

Same rules as :mod:`ocu_server.nav.kernels`: only integer / comparison work and IEEE-exact
float arithmetic (+, -, *, /, floor, comparisons) plus ``math.hypot`` (numba calls the C
library's ``hypot``, the same function numpy's ``np.hypot`` calls; checked bit-for-bit in
``tests/test_nav_planner_kernels.py``); no ``fastmath``. Each kernel reproduces the numpy code
it replaced exactly (kept in :mod:`ocu_server.nav.global_planner` as the reference and tested
against it), so trials stay bit-identical.

Compiled functions are cached on disk (``cache=True``); :func:`warm_up` compiles / loads them.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import numpy.typing as npt

from ocu_server.nav.kernels import local_path_span

F64Array = npt.NDArray[np.float64]
U8Array = npt.NDArray[np.uint8]
IntArray = npt.NDArray[np.intp]

INSCRIBED = 253.0
NO_INFORMATION = 255.0


@numba.njit(cache=True, nogil=True)
def traceback(tb: IntArray, step: IntArray, code: int, old: IntArray, pos: IntArray
              ) -> tuple[IntArray, int]:  # pragma: no cover - compiled
    """Flat cell codes of the Dijkstra path from cell ``code`` to the goal (``tb[c]``: index
    into ``step`` of the move from ``c`` towards the goal, -1 at the goal). Stops at the first
    cell of the previous traceback ``old`` (``pos[c]``: index of ``c`` in ``old``, -1 if not on
    it) and appends the rest of ``old`` from there (the two paths coincide beyond it). Updates
    ``pos`` for the returned path. Returns (codes, index of the junction in codes or -1)."""
    walked = []
    junction = -1
    tail_from = old.shape[0]
    c = code
    while True:
        walked.append(c)
        j = pos[c]
        if j >= 0:
            junction = len(walked) - 1
            tail_from = j + 1
            break
        o = tb[c]
        if o < 0:
            break
        c -= step[o]
    nw = len(walked)
    out = np.empty(nw + old.shape[0] - tail_from, dtype=np.intp)
    for k in range(nw):
        out[k] = walked[k]
    for k in range(tail_from, old.shape[0]):
        out[nw + k - tail_from] = old[k]
    for k in range(old.shape[0]):
        pos[old[k]] = -1
    for k in range(out.shape[0]):
        pos[out[k]] = k
    return out, junction


@numba.njit(cache=True, nogil=True, inline="always")
def _cost(grid: U8Array, x: float, y: float, ox: float, oy: float, res: float
          ) -> float:  # pragma: no cover - compiled
    """``GlobalPlanner._grid_cost`` of one point: the planning-grid cost, 255 off the grid."""
    ix = math.floor((x - ox) / res)
    iy = math.floor((y - oy) / res)
    h, w = grid.shape
    if ix < 0 or ix >= w or iy < 0 or iy >= h:
        return NO_INFORMATION
    return float(grid[int(iy), int(ix)])


@numba.njit(cache=True, nogil=True)
def resample(poly: F64Array, res: float) -> F64Array:  # pragma: no cover - compiled
    """The polyline ``poly`` (M >= 2, 2) sampled every ``res`` m of arc length, its end
    included: ``GlobalPlanner._resample_numpy`` step for step. Cumulative lengths ``s`` by a
    sequential sum of ``hypot`` segments (``np.cumsum``), samples ``q_i = i * res`` for
    ``i < ceil(s_last / res)`` then ``s_last`` (``np.arange``'s length and fill, then
    ``np.append``), and numpy's ``interp`` on each coordinate: the last ``j`` with ``s_j <=
    q``; ``fp_j`` at the last point or where ``s_j == q``; else ``slope * (q - s_j) + fp_j``
    with ``slope = (fp_j+1 - fp_j) / (s_j+1 - s_j)`` (and numpy's NaN fallbacks)."""
    m = poly.shape[0]
    s = np.empty(m)
    s[0] = 0.0
    acc = 0.0
    for i in range(m - 1):
        d = math.hypot(poly[i + 1, 0] - poly[i, 0], poly[i + 1, 1] - poly[i, 1])
        acc = d if i == 0 else acc + d
        s[i + 1] = acc
    last = s[m - 1]
    tmp = (last - 0.0) / res
    if not math.isfinite(tmp):
        raise ValueError("path length / res is not finite")
    nq = math.ceil(tmp) if tmp > 0.0 else 0
    out = np.empty((nq + 1, 2))
    j = 0
    for k in range(nq + 1):
        q = float(k) * res if k < nq else last
        # the last j with s[j] <= q (q >= 0 = s[0]; q <= last up to rounding)
        if q > s[m - 1]:
            j = m
        else:
            while j + 1 < m and s[j + 1] <= q:
                j += 1
            while j > 0 and s[j] > q:
                j -= 1
        for c in range(2):
            if j == m:
                out[k, c] = poly[m - 1, c]  # right of the last point: numpy's right = fp[-1]
            elif j == m - 1 or s[j] == q:
                out[k, c] = poly[j, c]
            else:
                slope = (poly[j + 1, c] - poly[j, c]) / (s[j + 1] - s[j])
                v = slope * (q - s[j]) + poly[j, c]
                if v != v:
                    v = slope * (q - s[j + 1]) + poly[j + 1, c]
                    if v != v and poly[j, c] == poly[j + 1, c]:
                        v = poly[j, c]
                out[k, c] = v
    return out


@numba.njit(cache=True, nogil=True)
def shortcut_anchors(pts: F64Array, grid: U8Array, ox: float, oy: float, res: float,
                     offsets: IntArray, spacing: float) -> IntArray:  # pragma: no cover
    """``GlobalPlanner._shortcut_anchors_numpy`` (the reference) compiled: indices of the kept
    points of the greedy cost-constrained straightening of ``pts`` (N, 2).

    From each anchor ``i`` the candidate run ends are ``unique(min(i + offsets, n - 1))``; a
    straight segment to ``j`` is sampled at ``linspace(0, 1, m)`` (``m`` from the longest
    candidate, as the reference, and numpy's linspace formula ``k * (1 / (m - 1))``, last = 1)
    and is admissible if no sample costs more than the highest point cost of the run ``i..j``
    nor is inscribed. The farthest admissible end is taken; candidates are tried from the
    farthest down and a segment's sampling stops at its first bad sample, which selects the
    same end as testing all of them."""
    n = pts.shape[0]
    if n <= 2:
        return np.arange(n).astype(np.intp)
    pc = np.empty(n)
    for k in range(n):
        pc[k] = _cost(grid, pts[k, 0], pts[k, 1], ox, oy, res)
    if pc[0] >= INSCRIBED:
        pc[0] = pc[1]
    anchors = [0]
    no = offsets.shape[0]
    js = np.empty(no, dtype=np.intp)
    run = np.empty(no)
    i = 0
    while i < n - 1:
        nj = 0
        for q in range(no):
            j = min(i + offsets[q], n - 1)
            if nj == 0 or j != js[nj - 1]:
                js[nj] = j
                nj += 1
        longest = 0.0
        for q in range(nj):
            d = math.hypot(pts[js[q], 0] - pts[i, 0], pts[js[q], 1] - pts[i, 1])
            if q == 0 or d > longest:
                longest = d
        m = max(2, math.ceil(longest / spacing) + 1)
        tstep = 1.0 / (m - 1)
        # highest point cost of the run i..js[q]
        r = pc[i]
        q = 0
        for k in range(i, js[nj - 1] + 1):
            if pc[k] > r:
                r = pc[k]
            while q < nj and js[q] == k:
                run[q] = r
                q += 1
        chosen = js[0]
        x0, y0 = pts[i, 0], pts[i, 1]
        for q in range(nj - 1, 0, -1):
            j = js[q]
            limit = run[q]
            ok = pc[i] <= limit and pc[i] < INSCRIBED
            dx = pts[j, 0] - x0
            dy = pts[j, 1] - y0
            k = 1
            while ok and k < m:
                t = 1.0 if k == m - 1 else k * tstep
                c = _cost(grid, x0 + t * dx, y0 + t * dy, ox, oy, res)
                if c > limit or c >= INSCRIBED:
                    ok = False
                k += 1
            if ok:
                chosen = j
                break
        anchors.append(chosen)
        i = chosen
    out = np.empty(len(anchors), dtype=np.intp)
    for k in range(len(anchors)):
        out[k] = anchors[k]
    return out


@numba.njit(cache=True, nogil=True)
def overlay_max(grid: U8Array, window: U8Array, ox: int, oy: int, f: int
                ) -> None:  # pragma: no cover - compiled
    """``grid[(i + oy) // f, (j + ox) // f] = max(that, window[i, j])`` for every window cell
    that lands on the grid (``np.maximum.at`` on the planning grid, as ``overlay`` did)."""
    h, w = grid.shape
    wh, ww = window.shape
    for i in range(wh):
        gy = (i + oy) // f
        if gy < 0 or gy >= h:
            continue
        for j in range(ww):
            gx = (j + ox) // f
            if gx < 0 or gx >= w:
                continue
            v = window[i, j]
            if v > grid[gy, gx]:
                grid[gy, gx] = v


@numba.njit(cache=True, nogil=True, inline="always")
def _tree_fix(tree: F64Array, leaf: int) -> None:  # pragma: no cover - compiled
    """Re-compute the minima on the path from tree node ``leaf`` up to the root (node 1)."""
    k = leaf >> 1
    while k >= 1:
        a, b = tree[2 * k], tree[2 * k + 1]
        tree[k] = a if a < b else b
        k >>= 1


@numba.njit(cache=True, nogil=True, inline="always")
def _tree_build(tree: F64Array, val: F64Array, cap: int, count: int) -> None:  # pragma: no cover
    for p in range(cap):
        tree[cap + p] = val[p] if p < count else np.inf
    for k in range(cap - 1, 0, -1):
        a, b = tree[2 * k], tree[2 * k + 1]
        tree[k] = a if a < b else b


NOT_POPPED = np.iinfo(np.intp).max
"""``pop_step`` of a cell not settled (yet)."""


@numba.njit(cache=True, nogil=True)
def max_cap(n: int) -> int:  # pragma: no cover - compiled
    """Leaves of the largest min-tree a queue over ``n`` cells needs (a power of 2, >= 128)."""
    cap = 128
    while cap < n:
        cap *= 2
    return cap


@numba.njit(cache=True, nogil=True)
def dijkstra_init(tb: IntArray, val: F64Array, ref: IntArray, cross: IntArray, tree: F64Array,
                  st: IntArray, goal: int) -> None:  # pragma: no cover - compiled
    """Queue ``goal`` (cost 0) on a fresh state of :func:`dijkstra_resume` (``cum`` all inf,
    ``tb`` all -2, ``pop_step`` all ``NOT_POPPED``, ``cross`` all -1: the caller's; ``val``,
    ``ref`` and ``tree`` may hold anything): ``st`` = [tree leaf count, queued, pops]."""
    cap = 128
    _tree_build(tree, val, cap, 0)
    tb[goal] = -1
    val[0] = 0.0
    ref[0] = goal
    cross[goal] = 0
    tree[cap] = 0.0
    _tree_fix(tree, cap)
    st[0] = cap
    st[1] = 1
    st[2] = 0


@numba.njit(cache=True, nogil=True)
def dijkstra_start(n: int, goal: int) -> tuple[F64Array, IntArray, IntArray, F64Array,
                                               IntArray, IntArray, F64Array, IntArray
                                               ]:  # pragma: no cover - compiled
    """The state of :func:`dijkstra_resume` for ``n`` flat cells with only ``goal`` queued:
    (cum, tb, pop_step, val, ref, cross, tree, st) where ``cum``/``tb`` are the results being
    filled, ``pop_step[c]`` the number of pops before ``c`` was settled (``NOT_POPPED``),
    ``val``/``ref`` the queue slots (value, cell), ``cross[c]`` the slot of a queued cell (-1),
    ``tree`` the min-tree over the slots and ``st`` = [tree leaf count, queued, pops so far].
    """
    cum = np.full(n, np.inf)
    tb = np.full(n, -2, dtype=np.intp)
    pop_step = np.full(n, NOT_POPPED, dtype=np.intp)
    val = np.empty(n)
    ref = np.empty(n, dtype=np.intp)
    cross = np.full(n, -1, dtype=np.intp)
    tree = np.empty(2 * max_cap(n))
    st = np.empty(3, dtype=np.intp)
    dijkstra_init(tb, val, ref, cross, tree, st, goal)
    return cum, tb, pop_step, val, ref, cross, tree, st


@numba.njit(cache=True, nogil=True)
def dijkstra_restore(cum: F64Array, tb: IntArray, pop_step: IntArray, val: F64Array,
                     ref: IntArray, cross: IntArray, tree: F64Array, st: IntArray,
                     cum0: F64Array, tb0: IntArray, pop0: IntArray, k: int, cap: int,
                     qval: F64Array, qref: IntArray, qtb: IntArray
                     ) -> None:  # pragma: no cover - compiled
    """Set a fresh state (as :func:`dijkstra_init` takes it) to the state after ``k`` pops of
    the run that settled ``cum0``/``tb0``/``pop0``, from that run's checkpoint at ``k`` (the
    tree's leaf count ``cap``, the queue slots' values ``qval``, cells ``qref`` and their
    predecessors ``qtb`` then): the cells settled before pop ``k`` with their final values,
    the queue as it was (the min-tree is a function of the slots and ``cap``)."""
    n = cum0.shape[0]
    for c in range(n):
        if pop0[c] < k:
            cum[c] = cum0[c]
            tb[c] = tb0[c]
            pop_step[c] = pop0[c]
    count = qval.shape[0]
    for p in range(count):
        val[p] = qval[p]
        ref[p] = qref[p]
        cross[qref[p]] = p
        tb[qref[p]] = qtb[p]
    _tree_build(tree, val, cap, count)
    st[0] = cap
    st[1] = count
    st[2] = k


@numba.njit(cache=True, nogil=True)
def first_read(changed: IntArray, pop_step: IntArray, h: int, w: int
               ) -> int:  # pragma: no cover - compiled
    """The earliest pop (of the run that filled ``pop_step``) that reads the traversal cost
    of a cell in ``changed`` (flat codes): a cell's cost is read when it is popped and when a
    neighbour is popped before it, so the minimum ``pop_step`` over the changed cells and
    their 8 neighbours (``NOT_POPPED`` if none of them is settled yet). A run on costs that
    differ only at ``changed`` makes exactly the same pops before that one."""
    best = NOT_POPPED
    for q in range(changed.shape[0]):
        c = changed[q]
        r = c // w
        col = c - r * w
        for dr in range(-1, 2):
            rr = r + dr
            if rr < 0 or rr >= h:
                continue
            for dc in range(-1, 2):
                cc = col + dc
                if cc < 0 or cc >= w:
                    continue
                v = pop_step[rr * w + cc]
                if v < best:
                    best = v
    return best


@numba.njit(cache=True, nogil=True)
def dijkstra_resume(trav: F64Array, dr: IntArray, dc: IntArray, length: F64Array,
                    cum: F64Array, tb: IntArray, pop_step: IntArray, val: F64Array,
                    ref: IntArray, cross: IntArray, tree: F64Array, st: IntArray,
                    target: int, stop_at: int) -> bool:  # pragma: no cover - compiled
    """Continue the Dijkstra of :func:`dijkstra_start`'s state until flat cell ``target`` is
    settled (popped: its ``cum`` and ``tb`` are final; ``target`` < 0: never), or ``stop_at``
    pops have been made in all (< 0: no limit), or the queue is empty. Returns True when the
    queue is empty (the field is complete).

    A cell's cost and predecessor are final when it is popped, and every cell on its
    traceback was popped before it (positive edge costs), so stopping here and resuming later
    pops the same cells in the same order as one uninterrupted run: the settled part of the
    field is bit-identical to :func:`dijkstra`'s."""
    h, w = trav.shape
    flat = trav.ravel()
    cap = st[0]
    count = st[1]
    pops = st[2]
    nmoves = dr.shape[0]
    while count > 0:
        if target >= 0 and cum[target] != np.inf:
            break
        if stop_at >= 0 and pops >= stop_at:
            break
        # pop: first slot with the minimum value
        k = 1
        while k < cap:
            k = 2 * k if tree[2 * k] <= tree[2 * k + 1] else 2 * k + 1
        p = k - cap
        cumcost = val[p]
        index = ref[p]
        last = count - 1
        cross[ref[last]] = p
        cross[ref[p]] = -1
        val[p] = val[last]
        ref[p] = ref[last]
        count -= 1
        if cap > 128 and count < cap // 4:
            cap //= 2
            _tree_build(tree, val, cap, count)
        else:
            tree[cap + p] = val[p] if p < count else np.inf
            _tree_fix(tree, cap + p)
            tree[cap + last] = np.inf
            _tree_fix(tree, cap + last)
        cum[index] = cumcost
        pop_step[index] = pops
        pops += 1
        r = index // w
        c = index - r * w
        cost = flat[index]
        for i in range(nmoves):
            nr = r + dr[i]
            nc = c + dc[i]
            if nr < 0 or nr >= h or nc < 0 or nc >= w:
                continue
            new = nr * w + nc
            if cum[new] != np.inf:
                continue
            new_cost = flat[new]
            if new_cost < 0.0 or new_cost == np.inf:
                continue
            new_cum = cumcost + length[i] * 0.5 * (cost + new_cost)
            if new_cum == np.inf:
                continue
            q = cross[new]
            if q != -1:
                if val[q] > new_cum:
                    val[q] = new_cum
                    tree[cap + q] = new_cum
                    _tree_fix(tree, cap + q)
                    tb[new] = i
                continue
            if count >= cap:
                cap *= 2
                _tree_build(tree, val, cap, count)
            val[count] = new_cum
            ref[count] = new
            cross[new] = count
            tree[cap + count] = new_cum
            _tree_fix(tree, cap + count)
            count += 1
            tb[new] = i
    st[0] = cap
    st[1] = count
    st[2] = pops
    done: bool = count == 0
    return done


@numba.njit(cache=True, nogil=True)
def dijkstra(trav: F64Array, goal: int, dr: IntArray, dc: IntArray, length: F64Array
             ) -> tuple[F64Array, IntArray]:  # pragma: no cover - compiled
    """Cost-to-go from flat cell ``goal`` over the 2-D traversal costs ``trav`` (inf or < 0 =
    impassable), the same computation as ``skimage.graph.MCP_Geometric(trav).find_costs``
    step for step, so the same potential and predecessors bit for bit (tested against it):

    - moves ``(dr[i], dc[i])`` of length ``length[i]`` in skimage's offset order, edge cost
      ``length * 0.5 * (cost_from + cost_to)`` added to the popped cumulative cost;
    - skimage's heap semantics: slots in push order, the pop takes the *first* slot holding
      the minimum (its tournament tree descends left on ties), the last slot moves into the
      popped one; a queued cell's value is lowered in place only if strictly lower, and only
      then does its predecessor change. (Here a min-tree over the slots, resized by powers of
      two as the queue grows and shrinks; the slot order, hence every tie, is the same.)

    Returns (cumulative cost per flat cell, inf if unreached; predecessor move index per cell:
    -1 at the goal, -2 if unreached). Hand-written: skimage's MCP spends ~1.2 ms of its
    ~5.4 ms per field in Python-level set-up on the 291 x 235 planning grid. The whole run
    of :func:`dijkstra_start` + :func:`dijkstra_resume` (which the planner uses lazily)."""
    cum, tb, pop, val, ref, cross, tree, st = dijkstra_start(trav.shape[0] * trav.shape[1], goal)
    dijkstra_resume(trav, dr, dc, length, cum, tb, pop, val, ref, cross, tree, st, -1, -1)
    return cum, tb


@numba.njit(cache=True, nogil=True)
def min_sq_distance_above(path: F64Array, x: float, y: float,
                          limit: float) -> bool:  # pragma: no cover - compiled
    """``((path[:, 0] - x) ** 2 + (path[:, 1] - y) ** 2).min() > limit`` (False if any
    squared distance is NaN, as ``np.min`` propagates it); at least one point."""
    best = math.inf
    for k in range(path.shape[0]):
        dx = path[k, 0] - x
        dy = path[k, 1] - y
        d2 = dx * dx + dy * dy
        if d2 != d2:
            return False
        if d2 < best:
            best = d2
    return best > limit


@numba.njit(cache=True, nogil=True)
def local_path_blocked(path: F64Array, x: float, y: float, prune2: float, half2: float,
                       r_circ: float, data: U8Array, ox: float, oy: float, res: float
                       ) -> bool:  # pragma: no cover - compiled
    """``Navigator._path_blocked_numpy``'s test: the local path of ``DwaPlanner.local_path``
    (from the first point within ``sqrt(prune2)`` of (x, y), or the first point, the run of
    points within ``sqrt(half2)`` that starts at the first such point) has a point farther
    than ``r_circ`` from (x, y) whose cell in ``data`` (255 off the grid) is inscribed (253)
    or lethal (254)."""
    a, b = local_path_span(path, x, y, prune2, half2)
    h, w = data.shape
    for k in range(a, b):
        if not math.hypot(path[k, 0] - x, path[k, 1] - y) > r_circ:
            continue
        ix = math.floor((path[k, 0] - ox) / res)
        iy = math.floor((path[k, 1] - oy) / res)
        if 0 <= ix < w and 0 <= iy < h:
            c = data[iy, ix]
            if c == 253 or c == 254:
                return True
    return False


def warm_up() -> float:
    """Compile (or load from the cache) every kernel here; returns the seconds it took."""
    t0 = time.perf_counter()
    pos = np.full(4, -1, dtype=np.intp)
    tb = np.array([-1, 0, 0, 0], dtype=np.intp)
    traceback(tb, np.array([1], dtype=np.intp), 1, np.empty(0, dtype=np.intp), pos)
    tb.setflags(write=False)  # a finished field's predecessors are read-only
    traceback(tb, np.array([1], dtype=np.intp), 1, np.empty(0, dtype=np.intp), pos)
    pts = np.array([[0.5, 0.5], [1.5, 0.5], [1.5, 1.5]])
    shortcut_anchors(pts, np.zeros((2, 2), dtype=np.uint8), 0.0, 0.0, 1.0,
                     np.arange(1, 3, dtype=np.intp), 0.7)
    one = np.ones(1, dtype=np.intp)
    overlay_max(np.zeros((2, 2), dtype=np.uint8), np.ones((2, 2), dtype=np.uint8), -1, 0, 2)
    dijkstra(np.ones((2, 2)), 0, one, one, np.ones(1))
    cum, tb2, pop, val, ref, cross, tree, st = dijkstra_start(4, 0)
    dijkstra_resume(np.ones((2, 2)), one, one, np.ones(1), cum, tb2, pop, val, ref, cross, tree,
                    st, 3, -1)
    fresh = dijkstra_start(4, 1)
    dijkstra_restore(*fresh, cum, tb2, pop, 1, 128, val[:1].copy(), ref[:1].copy(),
                     tb2[:1].copy())
    dijkstra_init(fresh[1], fresh[3], fresh[4], fresh[5], fresh[6], fresh[7], 0)
    first_read(np.zeros(1, dtype=np.intp), pop, 2, 2)
    resample(np.array([[0.0, 0.0], [1.0, 0.0]]), 0.3)
    min_sq_distance_above(pts, 0.0, 0.0, 1.0)
    local_path_blocked(pts, 0.0, 0.0, 1.0, 4.0, 0.3, np.zeros((2, 2), dtype=np.uint8), 0.0, 0.0,
                       1.0)
    return time.perf_counter() - t0


def warm_up_global() -> float:
    """Compile / load the global planner's, the laser's and the particle filter's kernels
    (this module, :mod:`ocu_server.sim.laser_kernels`, :mod:`ocu_server.nav.localization_kernels`);
    returns the seconds it took. ``kernels.warm_up()`` is meant to call it."""
    from ocu_server.nav import localization_kernels
    from ocu_server.sim import laser_kernels

    return warm_up() + laser_kernels.warm_up() + localization_kernels.warm_up()
