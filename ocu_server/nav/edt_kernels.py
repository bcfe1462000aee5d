"""Compiled exact squared Euclidean distance transform of the local costmap's window.

:func:`squared_edt` computes the same values as :func:`ocu_server.nav.kernels.squared_edt`
(Felzenszwalb & Huttenlocher's separable lower-envelope algorithm, in integers) with fewer
parabolas in the row pass: a column whose 1-D distance is a local maximum of its row (no
lower than either neighbour; plateaus and runs of obstacle cells included, ~80 % of the
columns of a maze window) can be the nearest only for its own cell, so it is left out of the
lower envelope and taken into account for its own cell alone. See :func:`squared_edt`.
:func:`inflate_window_known` is the local window's inflation on it, :func:`finish_update`
the local costmap update's compiled part after numpy's float32 ``hypot`` / ``arctan2``
(both the same values as the ``ocu_server.nav.kernels`` code they replace; see
benchmarks/README.md, "Local costmap distance transform, fourth pass").
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from ocu_server.nav import kernels

I32Array = npt.NDArray[np.int32]
BoolArray = npt.NDArray[np.bool_]
U8Array = npt.NDArray[np.uint8]
F32Array = npt.NDArray[np.float32]
F64Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_BIG = kernels._BIG
_LIMIT = np.int64(2**31 - 1)


@numba.njit(cache=True, nogil=True)
def squared_edt(mask: BoolArray) -> I32Array:  # pragma: no cover - compiled
    """Exact squared Euclidean distance (cells^2, int32) from each cell to the nearest
    ``True`` cell of ``mask`` (2-D); ``2**31 - 1`` everywhere if there is none. The same
    values as :func:`ocu_server.nav.kernels.squared_edt`.

    Row pass: cell j of a row takes ``min_q P_q(j)``, ``P_q(j) = g(q)^2 + (j - q)^2`` over
    the row's column distances ``g``. If ``g(q) >= g(q + 1)``, then for every ``j > q``
    ``P_{q+1}(j) <= P_q(j) - 2 (j - q) + 1 < P_q(j)``; likewise on the left. So a column
    whose ``g`` is no lower than either neighbour's (a missing neighbour counts as lower)
    is strictly beaten everywhere but at ``j = q``: it is left out of the lower envelope
    ``E`` (built over the other columns as before, the intersections as exact rationals),
    and every cell takes ``min(E(j), g(j)^2)`` (``g(j)^2`` is ``P_j(j)``; for a kept column
    it is no lower than ``E(j)``). Any minimiser of ``j`` other than ``j`` itself is
    therefore a kept column: the result is exact.
    """
    h, w = mask.shape
    big = _BIG
    limit = _LIMIT
    g = kernels.column_distances(mask)
    out = np.empty((h, w), dtype=np.int32)
    if w == 0:
        return out
    v = np.empty(w + 1, dtype=np.int64)
    # z[k] = zn[k] / zd[k] (zd > 0): where parabola k of the envelope starts (exact rationals)
    zn = np.empty(w + 1, dtype=np.int64)
    zd = np.empty(w + 1, dtype=np.int64)
    fq2 = np.empty(w + 1, dtype=np.int64)  # f(q) + q^2 of the envelope's parabolas
    # every finite value (h - 1)^2 + (w - 1)^2 at most: int32 arithmetic if that fits
    small = (h - 1) * (h - 1) + (w - 1) * (w - 1) <= 2**31 - 1
    lim32 = np.int32(2**31 - 1)
    r32 = np.int32(46341)  # the smallest g whose g^2 exceeds the limit
    kept = np.empty(w + 2, dtype=np.int64)
    zf = np.empty(w + 2, dtype=np.int64)  # floor(z[s]), at most w - 1
    nw8 = (w + 5) // 8  # words of 8 flags covering the w - 2 inner columns
    flag = np.empty(nw8 * 8 + 8, dtype=np.uint8)
    f64 = flag[:nw8 * 8].view(np.uint64)
    for i in range(h):
        grow = g[i]
        orow = out[i]
        # the kept columns, listed branch-free (the test is data-dependent: a branch on
        # it would be mispredicted often)
        nk = 0
        if w > 1 and grow[0] < big and grow[0] < grow[1]:
            kept[0] = 0
            nk = 1
        ga = grow[0:w - 2]
        gb = grow[1:w - 1]
        gc = grow[2:w]
        for q in range(w - 2):  # vectorised
            gq = gb[q]
            flag[q] = (gq < big) & ((gq < ga[q]) | (gq < gc[q]))
        for q in range(w - 2, nw8 * 8):
            flag[q] = 0
        for q8 in range(nw8):  # 8 flags at a time: most are 0
            if f64[q8] == 0:
                continue
            for q in range(q8 * 8, q8 * 8 + 8):
                kept[nk] = q + 1
                nk += flag[q]
        if w > 1 and grow[w - 1] < big and grow[w - 1] < grow[w - 2]:
            kept[nk] = w - 1
            nk += 1
        k = -1
        for t in range(nk):
            q = kept[t]
            gq = grow[q]
            a = np.int64(gq) * gq + q * q
            fq2[q] = a
            num = np.int64(0)
            den = np.int64(1)
            while k >= 0:
                p = v[k]
                num = a - fq2[p]
                den = 2 * (q - p)
                if k > 0 and num * zd[k] <= zn[k] * den:  # s <= z[k]: parabola k is hidden
                    k -= 1
                    continue
                break
            k += 1
            v[k] = q
            if k > 0:
                zn[k] = num
                zd[k] = den
        if k < 0:  # no kept column: each cell its own column's
            for j in range(w):
                gj = np.int64(grow[j])
                val = gj * gj
                orow[j] = val if val < limit else limit
            continue
        # envelope parabola s covers the integers j with z[s] < j <= z[s + 1]
        j = 0
        if small:  # int32 fill and a separate pass for the own columns: both vectorised
            # floor(z[s]) by float64 divisions, all first (independent: pipelined; an
            # int64 division costs ~4x more): exact, as |zn| < 2**53 (a non-integer
            # quotient is >= 1 / zd from the next integer, more than the rounding error)
            for s in range(1, k + 1):
                hz = math.floor(np.float64(zn[s]) / np.float64(zd[s]))
                zf[s] = hz if hz < w - 1 else w - 1
            zf[k + 1] = w - 1
            for s in range(k + 1):
                hi = zf[s + 1]
                p = v[s]
                pi = np.int32(p)
                base = np.int32(fq2[p] - p * p)
                for jj in range(j, hi + 1):
                    d = np.int32(jj) - pi
                    orow[jj] = base + d * d
                if hi + 1 > j:
                    j = hi + 1
            for jj in range(w):  # int32 throughout (vectorised): g^2, or the limit
                gj = grow[jj]
                gc = gj if gj < r32 else r32
                own = np.int32(gc * gc) if gj < r32 else lim32
                orow[jj] = own if own < orow[jj] else orow[jj]
            continue
        for s in range(k + 1):
            hi = w - 1
            if s < k:
                hz = zn[s + 1] // zd[s + 1]  # floor(z[s + 1]) (zd > 0)
                if hz < hi:
                    hi = hz
            p = v[s]
            base = fq2[p] - p * p
            while j <= hi:
                g64 = np.int64(grow[j])
                own64 = g64 * g64
                val = base + (j - p) * (j - p)
                val = own64 if own64 < val else val
                orow[j] = val if val < limit else limit
                j += 1
    return out


@numba.njit(cache=True, nogil=True)
def _any_set(mask: BoolArray) -> bool:  # pragma: no cover - compiled
    """Whether any cell of the (C-contiguous) mask is set."""
    flat = mask.reshape(-1)
    for i in range(flat.size):  # noqa: SIM110 - a plain loop compiles to a tight scan
        if flat[i]:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def inflate_window_known(lethal: BoolArray, unknown: BoolArray, lut: U8Array, res: float,
                         any_lethal: bool, any_unknown: bool
                         ) -> tuple[U8Array, F32Array, I32Array]:  # pragma: no cover
    """``costmap.inflate_sq(lethal, ..., unknown)`` (the same values; tested against it) in
    compiled passes with this module's :func:`squared_edt`, given whether any cell is lethal /
    unknown: costs by the table ``lut`` over squared cell distances, float32 distances
    ``sqrt(float32(sq)) * float32(res)``, unknown cells (not within the inscribed radius) 255,
    distances to lethal *or* unknown cells (0 on unknown cells that only border lethal or
    unknown ones)."""
    h, w = lethal.shape
    far = np.int32(2**31 - 1)
    r32 = np.float32(res)
    nl = np.int32(lut.size - 1)
    exposed = any_unknown and kernels._any_exposed(unknown, lethal)
    cost = np.empty((h, w), dtype=np.uint8)
    dist = np.empty((h, w), dtype=np.float32)
    un = unknown.view(np.uint8)
    if any_lethal:
        sq = squared_edt(lethal)
        zero = np.float32(0.0)
        hide = any_unknown and not exposed  # hidden unknown cells: distance 0
        for i in range(h):  # branch-free passes (selects) on 0-based row views
            srow = sq[i]
            crow = cost[i]
            drow = dist[i]
            urow = un[i]
            for j in range(w):  # the costs: a table look-up per cell, then unknown cells
                sj = srow[j]
                crow[j] = lut[sj if sj < nl else nl]
            for j in range(w):  # (a separate loop: vectorised, with a bitwise "and")
                c = crow[j]
                crow[j] = np.uint8(255) if (urow[j] != 0) & (c < 253) else c
            if hide:  # the distances (vectorised)
                for j in range(w):
                    uj = urow[j] != 0
                    s = srow[j]
                    drow[j] = zero if uj else np.sqrt(np.float32(s)) * r32
                    srow[j] = 0 if uj else s
            else:
                for j in range(w):
                    drow[j] = np.sqrt(np.float32(srow[j])) * r32
    else:
        sq = np.full((h, w), far, dtype=np.int32)
        for i in range(h):
            for j in range(w):
                if un[i, j]:
                    cost[i, j] = 255
                    dist[i, j] = 0.0
                    sq[i, j] = 0
                else:
                    cost[i, j] = 0
                    dist[i, j] = np.inf
    if exposed:
        sq = squared_edt(lethal | unknown)
        for i in range(h):
            for j in range(w):
                dist[i, j] = np.sqrt(np.float32(sq[i, j])) * r32
    return cost, dist, sq


@numba.njit(cache=True, nogil=True)
def finish_update(obstacles: BoolArray, built: BoolArray, clear_mark: bool, oyi: IntArray,
                  oxi: IntArray, rho: F32Array, phi: F32Array, ranges: F64Array,
                  angles: F64Array, res: float, raytrace_range: float, mark_range: float,
                  lx: float, ly: float, ltheta: float, ox: float, oy: float,
                  foot_k: int, px: float, py: float, cos_r: float, sin_r: float,
                  edges: F64Array, area2: float, force: bool, use_static: bool,
                  static_lethal: BoolArray, static_unknown: BoolArray, off_x: int, off_y: int,
                  lethal: BoolArray, unknown: BoolArray, lut: U8Array
                  ) -> tuple[bool, U8Array, F32Array, I32Array]:  # pragma: no cover
    """``LocalCostmap.update`` after the numpy part, in one call (the same kernels in the
    same order): the clearing and marking (if ``clear_mark``, see
    :func:`kernels.clear_and_mark`), the footprint clearing (if ``foot_k >= 0``: the cells
    within ``foot_k`` of the robot's cell (px, py, heading cos / sin), see
    :func:`kernels.clear_footprint`), the comparison with the layer of the last rebuild
    ``built`` (copied if changed) and, if it changed or ``force``, the window's masks
    (:func:`kernels.compose_into`) and their inflation (:func:`inflate_window_known`).
    Returns ``(rebuilt, cost, distance, sq)`` (empty arrays if not rebuilt)."""
    n_h, n_w = obstacles.shape
    if clear_mark:
        kernels.clear_and_mark(obstacles, oyi, oxi, rho, phi, ranges, angles, res,
                               raytrace_range, mark_range, lx, ly, ltheta, ox, oy)
    if foot_k >= 0:
        cx = math.floor((px - ox) / res)
        cy = math.floor((py - oy) / res)
        x0, x1 = max(cx - foot_k, 0), min(cx + foot_k + 1, n_w)
        y0, y1 = max(cy - foot_k, 0), min(cy + foot_k + 1, n_h)
        if x0 < x1 and y0 < y1:
            kernels.clear_footprint(obstacles, x0, x1, y0, y1, ox, oy, res, px, py, cos_r,
                                    sin_r, edges, area2)
    changed = kernels.copy_if_changed(obstacles, built)
    if not changed and not force:
        return (False, np.empty((0, 0), dtype=np.uint8), np.empty((0, 0), dtype=np.float32),
                np.empty((0, 0), dtype=np.int32))
    if use_static:
        any_l, any_u = kernels.compose_into(obstacles, static_lethal, static_unknown, off_x,
                                            off_y, True, lethal, unknown)
    else:
        any_l, any_u = kernels.compose_into(obstacles, obstacles, obstacles, 0, 0, False,
                                            lethal, unknown)
    cost, dist, sq = inflate_window_known(lethal, unknown, lut, res, any_l, any_u)
    return True, cost, dist, sq


def warm_up() -> None:
    """Compile / load this module's kernels (on a tiny window)."""
    m = np.zeros((3, 3), dtype=np.bool_)
    m[1, 1] = True
    u = np.zeros((3, 3), dtype=np.bool_)
    u[0, 0] = True
    lut = np.zeros(4, dtype=np.uint8)
    lut.setflags(write=False)  # as costmap._cost_table's (a read-only array is its own type)
    squared_edt(m)
    inflate_window_known(m, u, lut, 0.025, True, True)
    e = np.empty(0, dtype=np.intp)
    f32 = np.empty(0, dtype=np.float32)
    r = np.ones(2)
    finish_update(m.copy(), m.copy(), True, e, e, f32, f32, r, np.zeros(2), 0.025, 4.0, 4.0,
                  0.0, 0.0, 0.0, 0.0, 0.0, 1, 0.0, 0.0, 1.0, 0.0, np.zeros((1, 4)), 1.0, True,
                  True, m, u, 0, 0, m.copy(), m.copy(), lut)
