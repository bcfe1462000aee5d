"""Compiled (numba) inner loops of the navigation hot path.

Mostly integer / comparison work and IEEE-exact float arithmetic (+, -, *, /, sqrt, floor).
Transcendental functions are avoided where numpy's result must be reproduced and numpy may
round differently from the C library that LLVM calls (numpy's SIMD exp and float32 arctan2
do): ``exp`` stays in tables built by numpy, float32 ``arctan2`` / ``hypot`` stay numpy calls.
Float64 ``sin`` / ``cos`` are used (LLVM lowers ``math.sin`` to libm's ``sin``, which is what
numpy's float64 sin / cos compute on this platform: 0 differences in 2e6 arguments, measured):
the local costmap's beam directions, and the DWA's per-rollout rotation of its heading
recurrence (a documented numerical change, see :func:`score_rollouts` and
benchmarks/README.md). Float32 expressions are written with float32 operands throughout, so
each operation rounds to float32 as the numpy code it replaces did. No ``fastmath`` (it would
allow re-association and FMA contraction).

Compiled functions are cached on disk (``cache=True``, in ``__pycache__`` or
``NUMBA_CACHE_DIR``); :func:`warm_up` compiles / loads them all, and reports how long that took,
so a caller can account for it once per process.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import numpy.typing as npt

I32Array = npt.NDArray[np.int32]
BoolArray = npt.NDArray[np.bool_]
F64Array = npt.NDArray[np.float64]
F32Array = npt.NDArray[np.float32]
U8Array = npt.NDArray[np.uint8]
IntArray = npt.NDArray[np.intp]

_BIG = np.int32(1 << 20)  # column_distances of a column without obstacles


@numba.njit(cache=True, nogil=True)
def column_distances(mask: BoolArray) -> I32Array:  # pragma: no cover - compiled
    """1-D distance (cells, int32) from each cell to the nearest ``True`` cell of ``mask`` in
    its column (``2**20`` if the column has none): a pass up and a pass down, branch-free on
    0-based row views (which LLVM vectorises)."""
    h, w = mask.shape
    big = _BIG
    g = np.empty((h, w), dtype=np.int32)
    m8 = mask.view(np.uint8)
    if h == 0:
        return g
    grow = g[0]
    mrow = m8[0]
    for j in range(w):
        grow[j] = 0 if mrow[j] else big
    for i in range(1, h):
        prev = g[i - 1]
        grow = g[i]
        mrow = m8[i]
        for j in range(w):
            u = prev[j] + 1
            u = u if u < big else big
            grow[j] = 0 if mrow[j] else u
    for i in range(h - 2, -1, -1):
        nxt = g[i + 1]
        grow = g[i]
        for j in range(w):
            u = nxt[j] + 1
            grow[j] = u if u < grow[j] else grow[j]
    return g


@numba.njit(cache=True, nogil=True)
def squared_edt(mask: BoolArray) -> I32Array:  # pragma: no cover - compiled
    """Exact squared Euclidean distance (cells^2, int32) from each cell to the nearest ``True``
    cell of ``mask`` (2-D); ``2**31 - 1`` everywhere if there is none.

    Felzenszwalb & Huttenlocher's separable lower-envelope algorithm (Theory of Computing 8,
    2012): a 1-D distance along every column, then the lower envelope of parabolas along every
    row, in integers (the parabola intersections in float64 are exact enough: on a tie both
    parabolas give the same integer). Hand-written because scipy's feature transform (the
    previous implementation, same values) costs ~0.8 ms on a 160 x 160 window and dominated
    the local costmap update.
    """
    h, w = mask.shape
    big = _BIG
    g = column_distances(mask)  # 1-D distances along the columns
    out = np.empty((h, w), dtype=np.int32)
    v = np.empty(w, dtype=np.int64)
    # z[k] = zn[k] / zd[k] (zd > 0): where parabola k of the envelope starts (exact rationals)
    zn = np.empty(w, dtype=np.int64)
    zd = np.empty(w, dtype=np.int64)
    fq2 = np.empty(w, dtype=np.int64)  # f(q) + q^2 of the envelope's parabolas
    limit = np.int64(2**31 - 1)
    for i in range(h):
        grow = g[i]
        orow = out[i]
        k = -1
        for q in range(w):
            gq = grow[q]
            if gq >= big:
                continue
            if gq == 0 and 0 < q < w - 1 and grow[q - 1] == 0 and grow[q + 1] == 0:
                # inside a run of obstacle cells: for any other cell one of the run's ends
                # is nearer, so this parabola is never the lowest (its own cell's 0 is
                # written below)
                continue
            a = np.int64(gq) * gq + q * q
            fq2[q] = a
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
        if k < 0:
            for j in range(w):
                orow[j] = limit
            continue
        # envelope parabola s covers the integers j with z[s] < j <= z[s + 1]: fill them
        # (no test per cell)
        j = 0
        for s in range(k + 1):
            hi = w - 1
            if s < k:
                hz = zn[s + 1] // zd[s + 1]  # floor(z[s + 1]) (zd > 0)
                if hz < hi:
                    hi = hz
            p = v[s]
            base = fq2[p] - p * p
            while j <= hi:
                val = base + (j - p) * (j - p)
                orow[j] = val if val < limit else limit
                j += 1
        for j in range(w):  # the obstacle cells skipped above
            orow[j] = 0 if grow[j] == 0 else orow[j]
    return out


@numba.njit(cache=True, nogil=True)
def _any_exposed(unknown: BoolArray, lethal: BoolArray) -> bool:  # pragma: no cover
    """Whether an unknown cell has an 8-neighbour that is neither unknown nor lethal, i.e.
    whether an open cell has an unknown cell in its 3 x 3 neighbourhood: per row, the column
    ORs of the unknown rows above / at / below it, then a branch-free 3-wide OR along the row
    (~7x faster than testing each unknown cell's neighbours on a mostly-unknown window), on
    0-based row views (vectorised, see :func:`roll_into`)."""
    h, w = unknown.shape
    u = unknown.view(np.uint8)
    le = lethal.view(np.uint8)
    col = np.zeros(w + 2, dtype=np.uint8)
    one = np.uint8(1)
    for i in range(h):
        lo = i - 1 if i > 0 else 0
        hi = i + 1 if i < h - 1 else h - 1
        ua = u[lo]
        ub = u[i]
        uc = u[hi]
        lr = le[i]
        cmid = col[1:w + 1]
        for j in range(w):
            cmid[j] = ua[j] | ub[j] | uc[j]
        c0 = col[0:w]
        c2 = col[2:w + 2]
        acc = np.uint8(0)
        for j in range(w):
            acc |= (c0[j] | cmid[j] | c2[j]) & ~(ub[j] | lr[j]) & one
        if acc:
            return True
    return False


@numba.njit(cache=True, nogil=True)
def roll_window(obstacles: BoolArray, dx: int, dy: int) -> BoolArray:  # pragma: no cover
    """The obstacle layer moved with its window by (dx, dy) cells (cells that come into view
    are unmarked); a new array."""
    h, w = obstacles.shape
    out = np.zeros((h, w), dtype=np.bool_)
    if abs(dx) < w and abs(dy) < h:
        out[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)] = \
            obstacles[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)]
    return out


@numba.njit(cache=True, nogil=True)
def roll_into(src: BoolArray, dst: BoolArray, dx: int, dy: int) -> None:  # pragma: no cover
    """:func:`roll_window` into ``dst`` (same shape, C-contiguous; overwritten): the layer
    ``src`` moved with its window by (dx, dy) cells, cells that come into view unmarked.

    Row by row as bytes, through 1-D row views indexed from 0 (numba then knows no index
    is negative, and LLVM vectorises the copy: ~10x faster than 2-D indexing)."""
    h, w = src.shape
    s8 = src.view(np.uint8)
    d8 = dst.view(np.uint8)
    z = np.uint8(0)
    if abs(dx) >= w or abs(dy) >= h:
        for i in range(h):
            drow = d8[i]
            for j in range(w):
                drow[j] = z
        return
    j0, j1 = max(-dx, 0), w + min(-dx, 0)  # destination columns that have a source
    m = j1 - j0
    for i in range(h):
        si = i + dy
        drow = d8[i]
        if si < 0 or si >= h:
            for j in range(w):
                drow[j] = z
            continue
        srow = s8[si, j0 + dx:j1 + dx]
        dmid = drow[j0:j1]
        for j in range(j0):
            drow[j] = z
        for j in range(m):
            dmid[j] = srow[j]
        for j in range(j1, w):
            drow[j] = z


@numba.njit(cache=True, nogil=True, inline="always")
def _compose_off_map(orow: U8Array, lrow: U8Array, urow: U8Array, j0: int, j1: int
                     ) -> tuple[np.uint8, np.uint8]:  # pragma: no cover - compiled
    """Columns j0 .. j1 - 1 of a window row off the static map: lethal where marked, else
    unknown; returns the ORs of both."""
    one = np.uint8(1)
    al = np.uint8(0)
    au = np.uint8(0)
    for j in range(j0, j1):
        x = orow[j]
        lrow[j] = x
        urow[j] = x ^ one
        al |= x
        au |= x ^ one
    return al, au


@numba.njit(cache=True, nogil=True)
def compose_into(obstacles: BoolArray, static_lethal: BoolArray, static_unknown: BoolArray,
                 off_x: int, off_y: int, use_static: bool, lethal: BoolArray,
                 unknown: BoolArray) -> tuple[bool, bool]:  # pragma: no cover - compiled
    """:func:`compose_window` into the C-contiguous ``lethal`` and ``unknown`` (overwritten),
    row by row as bytes through 0-based row views (see :func:`roll_into`); returns (any
    lethal, any unknown) cell."""
    h, w = obstacles.shape
    ob = obstacles.view(np.uint8)
    le = lethal.view(np.uint8)
    un = unknown.view(np.uint8)
    one = np.uint8(1)
    any_l = np.uint8(0)
    any_u = np.uint8(0)
    if not use_static:
        for i in range(h):
            orow = ob[i]
            lrow = le[i]
            urow = un[i]
            for j in range(w):
                x = orow[j]
                lrow[j] = x
                any_l |= x
                urow[j] = np.uint8(0)
        return any_l != 0, False
    sh, sw = static_lethal.shape
    i0, i1 = max(-off_y, 0), min(sh - off_y, h)
    j0, j1 = max(-off_x, 0), min(sw - off_x, w)
    sl = static_lethal.view(np.uint8)
    su = static_unknown.view(np.uint8)
    for i in range(h):
        orow = ob[i]
        lrow = le[i]
        urow = un[i]
        if i < i0 or i >= i1 or j1 <= j0:  # off the static map: unknown unless marked
            al, au = _compose_off_map(orow, lrow, urow, 0, w)
            any_l |= al
            any_u |= au
            continue
        al, au = _compose_off_map(orow, lrow, urow, 0, j0)
        any_l |= al
        any_u |= au
        al, au = _compose_off_map(orow, lrow, urow, j1, w)
        any_l |= al
        any_u |= au
        srow = sl[i + off_y, j0 + off_x:j1 + off_x]
        qrow = su[i + off_y, j0 + off_x:j1 + off_x]
        omid = orow[j0:j1]
        lmid = lrow[j0:j1]
        umid = urow[j0:j1]
        for j in range(j1 - j0):  # branch-free (bools as 0 / 1 bytes)
            lj = omid[j] | srow[j]
            uj = qrow[j] & (lj ^ one)
            lmid[j] = lj
            umid[j] = uj
            any_l |= lj
            any_u |= uj
    return any_l != 0, any_u != 0


@numba.njit(cache=True, nogil=True)
def marked_in_laser_frame(obstacles: BoolArray, res: float, off_x: float, off_y: float,
                          cos_l: float, sin_l: float
                          ) -> tuple[IntArray, IntArray, F32Array, F32Array]:  # pragma: no cover
    """The marked cells (row-major, as ``np.nonzero``) and their centres in the laser frame,
    in float32 as ``LocalCostmap.update`` computes them: ``d = (j + 0.5) res + off`` (float32),
    ``fx = c dx + s dy``, ``fy = c dy - s dx`` with ``c, s = float32(cos_l), float32(sin_l)``."""
    w = obstacles.shape[1]
    flat = obstacles.reshape(-1).view(np.uint8)
    m = 0
    for q in range(flat.size):
        m += flat[q]
    oyi = np.empty(m, dtype=np.intp)
    oxi = np.empty(m, dtype=np.intp)
    fx = np.empty(m, dtype=np.float32)
    fy = np.empty(m, dtype=np.float32)
    r32 = np.float32(res)
    half = np.float32(0.5)
    ox = np.float32(off_x)
    oy = np.float32(off_y)
    c = np.float32(cos_l)
    s = np.float32(sin_l)
    k = 0
    n8 = flat.size // 8
    w64 = flat[:n8 * 8].view(np.uint64)
    for q8 in range(n8 + 1):
        if q8 < n8 and w64[q8] == 0:  # 8 unmarked cells
            continue
        for q in range(q8 * 8, min(q8 * 8 + 8, flat.size)):
            if flat[q]:
                i = q // w
                j = q - i * w
                dx = (np.float32(j) + half) * r32 + ox
                dy = (np.float32(i) + half) * r32 + oy
                oyi[k] = i
                oxi[k] = j
                fx[k] = c * dx + s * dy
                fy[k] = c * dy - s * dx
                k += 1
    return oyi, oxi, fx, fy


@numba.njit(cache=True, nogil=True)
def clear_and_mark(obstacles: BoolArray, oyi: IntArray, oxi: IntArray, rho: F32Array,
                   phi: F32Array, ranges: F64Array, angles: F64Array, res: float,
                   raytrace_range: float, mark_range: float, lx: float, ly: float,
                   ltheta: float, ox: float, oy: float) -> None:  # pragma: no cover
    """``LocalCostmap.update``'s clearing and marking, in place on ``obstacles``: the marked
    cells (oyi, oxi) at laser-frame range ``rho`` and bearing ``phi`` (float32, numpy's
    hypot / arctan2) are cleared when closer than both the raytrace range and their beam's
    range minus half a cell; then every beam end closer than ``mark_range`` marks its cell
    (laser pose (lx, ly, ltheta), window corner (ox, oy)). Beam directions ``cos`` / ``sin``
    of ``ltheta + angle`` come from the C library, as numpy's float64 cos / sin do."""
    h, w = obstacles.shape
    na = angles.size
    if na >= 2:
        a0 = angles[0]
        step = (angles[na - 1] - a0) / (na - 1)
        for q in range(oyi.size):
            k = int(np.rint((np.float64(phi[q]) - a0) / step))
            if k < 0 or k >= na:
                continue
            limit = ranges[k] - 0.5 * res
            if raytrace_range < limit:
                limit = raytrace_range
            if np.float64(rho[q]) < limit:
                obstacles[oyi[q], oxi[q]] = False
    for b in range(ranges.size):
        r = ranges[b]
        if not (np.isfinite(r) and r < mark_range):
            continue
        px = lx + r * math.cos(ltheta + angles[b])
        py = ly + r * math.sin(ltheta + angles[b])
        ix = math.floor((px - ox) / res)
        iy = math.floor((py - oy) / res)
        if 0 <= ix < w and 0 <= iy < h:
            obstacles[iy, ix] = True


@numba.njit(cache=True, nogil=True)
def clear_footprint(obstacles: BoolArray, x0: int, x1: int, y0: int, y1: int, ox: float,
                    oy: float, res: float, px: float, py: float, c: float, s: float,
                    edges: F64Array, area2: float) -> None:  # pragma: no cover - compiled
    """``LocalCostmap._clear_footprint`` in place: unmark the cells of rows y0 .. y1 - 1,
    columns x0 .. x1 - 1 whose centres lie inside the convex footprint (edges (E, 4): ax, ay,
    bx, by, robot frame) of the robot at (px, py) with heading cos / sin (c, s)."""
    for i in range(y0, y1):
        for j in range(x0, x1):
            if not obstacles[i, j]:
                continue
            gx = ox + (j + 0.5) * res - px
            gy = oy + (i + 0.5) * res - py
            fx = c * gx + s * gy
            fy = -s * gx + c * gy
            inside = True
            for e in range(edges.shape[0]):
                ax, ay, bx, by = edges[e, 0], edges[e, 1], edges[e, 2], edges[e, 3]
                cross = (bx - ax) * (fy - ay) - (by - ay) * (fx - ax)
                if not cross * area2 >= 0.0:
                    inside = False
            if inside:
                obstacles[i, j] = False


@numba.njit(cache=True, nogil=True)
def copy_if_changed(src: BoolArray, dst: BoolArray) -> bool:  # pragma: no cover - compiled
    """Whether ``src`` differs from ``dst`` (same shape, both C-contiguous); if so ``dst``
    becomes a copy. Compared 8 bytes at a time where the size allows."""
    a = src.reshape(-1).view(np.uint8)
    b = dst.reshape(-1).view(np.uint8)
    n = a.size
    n8 = n // 8
    diff = np.uint64(0)
    if n8 > 0:
        a64 = a[:n8 * 8].view(np.uint64)
        b64 = b[:n8 * 8].view(np.uint64)
        for i in range(n8):
            diff |= a64[i] ^ b64[i]
    for i in range(n8 * 8, n):
        diff |= np.uint64(a[i] ^ b[i])
    if diff:
        for i in range(n):  # (a loop: numba's slice assignment is ~5x slower here)
            b[i] = a[i]
        return True
    return False


@numba.njit(cache=True, nogil=True)
def compose_window(obstacles: BoolArray, static_lethal: BoolArray, static_unknown: BoolArray,
                   off_x: int, off_y: int, use_static: bool
                   ) -> tuple[BoolArray, BoolArray]:  # pragma: no cover - compiled
    """The local window's (lethal, unknown) masks: the laser obstacles, plus (if
    ``use_static``) the static layer's lethal cells, the static unknown cells that are not
    lethal, and everything off the static map unknown; the window's cell (0, 0) is the static
    map's (off_x, off_y)."""
    h, w = obstacles.shape
    lethal = obstacles.copy()
    if not use_static:
        return lethal, np.zeros((h, w), dtype=np.bool_)
    unknown = ~obstacles  # off the static map: unknown unless marked
    sh, sw = static_lethal.shape
    i0, i1 = max(-off_y, 0), min(sh - off_y, h)
    j0, j1 = max(-off_x, 0), min(sw - off_x, w)
    if i1 > i0 and j1 > j0:
        ob = obstacles.view(np.uint8)
        le = lethal.view(np.uint8)
        un = unknown.view(np.uint8)
        sl = static_lethal.view(np.uint8)
        su = static_unknown.view(np.uint8)
        for i in range(i0, i1):
            si = i + off_y
            for j in range(j0, j1):  # branch-free (bools as 0 / 1 bytes)
                lj = ob[i, j] | sl[si, j + off_x]
                le[i, j] = lj
                un[i, j] = su[si, j + off_x] & (lj ^ np.uint8(1))
    return lethal, unknown


@numba.njit(cache=True, nogil=True)
def costs_at(data: U8Array, origin_x: float, origin_y: float, res: float, xs: F64Array,
             ys: F64Array) -> U8Array:  # pragma: no cover - compiled
    """``Costmap.cost_at``: the costs of the cells ``floor((x - origin) / res)`` holding the
    world points (m), 255 off the grid."""
    h, w = data.shape
    out = np.empty(xs.size, dtype=np.uint8)
    for i in range(xs.size):
        fx = math.floor((xs[i] - origin_x) / res)
        fy = math.floor((ys[i] - origin_y) / res)
        out[i] = data[fy, fx] if 0 <= fx < w and 0 <= fy < h else np.uint8(255)
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _cell_of(a: float, inv: float, res: float) -> int:  # pragma: no cover - compiled
    """``math.floor(a / res)`` exactly, by a multiplication where that is safe: ``a * inv``
    (``inv = 1 / res`` rounded) is within 4 ulp of ``a / res``, so where it is below 1e6 in
    magnitude and more than 1e-6 from an integer both have the same floor; otherwise (and for
    NaN) the division."""
    q = a * inv
    f = math.floor(q)
    d = q - f
    if d > 1e-6 and d < 1.0 - 1e-6 and abs(q) < 1e6:
        return int(f)
    return math.floor(a / res)


@numba.njit(cache=True, nogil=True)
def dwa_candidates(v_min: float, dv: float, nv: int, w_min: float, dw: float, nw: int,
                   forward: bool, min_in_place: float, escape_vel: float
                   ) -> tuple[F64Array, F64Array, F64Array]:  # pragma: no cover - compiled
    """``DwaPlanner.compute``'s candidate list, the same values in the same order:
    ``(vs, ws, raw)``: per speed ``v_min + dv k`` (if ``forward``), w = 0 then
    ``w_min + dw j`` (j < nw - 1); then the nw rotations in place (the raw rates ``w_min + dw
    j`` pushed out to ``+-min_in_place``); then the escape reverse."""
    nf = nv * nw if forward else 0
    vs = np.empty(nf + nw + 1, dtype=np.float64)
    ws = np.empty(nf + nw + 1, dtype=np.float64)
    raw = np.empty(nw, dtype=np.float64)
    for k in range(nv if forward else 0):
        v = v_min + dv * float(k)
        for j in range(nw):
            vs[k * nw + j] = v
            ws[k * nw + j] = 0.0 if j == 0 else w_min + dw * float(j - 1)
    for j in range(nw):
        rj = w_min + dw * float(j)
        raw[j] = rj
        vs[nf + j] = 0.0
        if rj > 0.0:
            ws[nf + j] = rj if rj > min_in_place else min_in_place
        else:
            ws[nf + j] = rj if rj < -min_in_place else -min_in_place
    vs[nf + nw] = escape_vel
    ws[nf + nw] = 0.0
    return vs, ws, raw


@numba.njit(cache=True, nogil=True)
def densify(s: F64Array, px: F64Array, py: F64Array, step: float
            ) -> tuple[F64Array, F64Array]:  # pragma: no cover - compiled
    """``np.interp(q, s, px)``, ``np.interp(q, s, py)`` at ``q = np.append(np.arange(0.0,
    s[-1], step), s[-1])`` (``s`` non-decreasing from 0: arc lengths), with numpy's
    arithmetic: ``q_i = i * step`` for i < ceil(s[-1] / step), and at ``x`` the segment j
    with ``s[j] <= x < s[j + 1]`` (the last one if several), ``slope * (x - s[j]) + v[j]``,
    ``slope = (v[j + 1] - v[j]) / (s[j + 1] - s[j])``; ``v[j]`` where ``x == s[j]`` and at
    the end. (numpy's interp on a path of a few hundred points costs more in call overhead
    than in work.)"""
    n = s.size
    end = s[n - 1]
    m = math.ceil(end / step) if end > 0.0 else 0
    qx = np.empty(m + 1, dtype=np.float64)
    qy = np.empty(m + 1, dtype=np.float64)
    j = 0
    j_sl = -1  # the segment whose slopes are in sl_x, sl_y
    sl_x = 0.0
    sl_y = 0.0
    for i in range(m + 1):
        x = float(i) * step if i < m else end
        while j + 1 < n and s[j + 1] <= x:
            j += 1
        if j == n - 1 or s[j] == x:
            qx[i] = px[j]
            qy[i] = py[j]
            continue
        if j != j_sl:  # (the same division for every point of a segment: once)
            den = s[j + 1] - s[j]
            sl_x = (px[j + 1] - px[j]) / den
            sl_y = (py[j + 1] - py[j]) / den
            j_sl = j
        qx[i] = _interp_at(x, s[j], s[j + 1], px[j], px[j + 1], sl_x)
        qy[i] = _interp_at(x, s[j], s[j + 1], py[j], py[j + 1], sl_y)
    return qx, qy


@numba.njit(cache=True, nogil=True, inline="always")
def _interp_at(x: float, s0: float, s1: float, v0: float, v1: float, slope: float
               ) -> float:  # pragma: no cover - compiled
    """numpy's ``interp`` on the segment (s0, v0) - (s1, v1) of slope ``slope``."""
    r = slope * (x - s0) + v0
    if np.isnan(r):
        r = slope * (x - s1) + v1
        if np.isnan(r) and v0 == v1:
            r = v0
    return r


@numba.njit(cache=True, nogil=True)
def path_cells(px: F64Array, py: F64Array, origin_x: float, origin_y: float, res: float,
               width: int, height: int) -> tuple[IntArray, F64Array]:  # pragma: no cover
    """``DwaPlanner._path_cells`` after the densification: the window cells (P, 2) (ix, iy)
    of the points inside the grid, consecutive repeats dropped, and the 4-connected path length
    (cells) from each to the last one."""
    n = px.size
    ix = np.empty(n, dtype=np.intp)
    iy = np.empty(n, dtype=np.intp)
    m = 0
    inv = 1.0 / res
    for i in range(n):
        cx = _cell_of(px[i] - origin_x, inv, res)
        cy = _cell_of(py[i] - origin_y, inv, res)
        if not (0 <= cx < width and 0 <= cy < height):
            continue
        if m > 0 and cx == ix[m - 1] and cy == iy[m - 1]:
            continue
        ix[m] = cx
        iy[m] = cy
        m += 1
    cells = np.empty((m, 2), dtype=np.intp)
    remaining = np.zeros(m, dtype=np.float64)
    acc = 0.0
    for i in range(m - 1, -1, -1):
        cells[i, 0] = ix[i]
        cells[i, 1] = iy[i]
        if i < m - 1:
            acc += float(abs(ix[i + 1] - ix[i]) + abs(iy[i + 1] - iy[i]))
            remaining[i] = acc
    return cells, remaining


@numba.njit(cache=True, nogil=True, inline="always")
def _rotate(c: float, s: float, cd: float, sd: float) -> tuple[float, float]:  # pragma: no cover
    """(cos, sin) of a heading turned by the step angle whose cos/sin are ``cd``/``sd``
    (angle addition): one rotation per rollout step instead of a sin and a cos per point."""
    return c * cd - s * sd, s * cd + c * sd


@numba.njit(cache=True, nogil=True, inline="always")
def _arc_point(straight: bool, v: float, vw: float, t: float, x0: float, y0: float,
               cos0: float, sin0: float, c_th: float, s_th: float
               ) -> tuple[float, float]:  # pragma: no cover - compiled
    """World point (m) of a constant (v, w) arc after ``t`` s from (x0, y0) at heading
    cos0/sin0, given the heading's cos/sin now; ``vw`` = v / w (a straight line when
    ``straight``)."""
    if straight:
        vt = v * t
        return x0 + vt * cos0, y0 + vt * sin0
    return x0 + vw * (s_th - sin0), y0 - vw * (c_th - cos0)


@numba.njit(cache=True, nogil=True, inline="always")
def _sift_down(heap: IntArray, size: int, i: int, key: F64Array) -> None:  # pragma: no cover
    """Restore the min-heap ``heap[:size]`` of indices ordered by (``key[index]``, index)
    below position ``i``."""
    while True:
        a = 2 * i + 1
        if a >= size:
            return
        b = a + 1
        if b < size:
            ka = key[heap[a]]
            kb = key[heap[b]]
            if kb < ka or (kb == ka and heap[b] < heap[a]):
                a = b
        kc = key[heap[a]]
        ki = key[heap[i]]
        if kc < ki or (kc == ki and heap[a] < heap[i]):
            t = heap[i]
            heap[i] = heap[a]
            heap[a] = t
            i = a
        else:
            return


@numba.njit(cache=True, nogil=True)
def _sq_thresholds(res: float, band_dist: float, unsure_dist: float
                   ) -> tuple[int, int]:  # pragma: no cover - compiled
    """(S_band, S_unsure): the squared cell distances ``s`` whose distance ``float64(sqrt(
    float32(s)) * float32(res))`` is ``< band_dist`` are exactly ``s < S_band``, those whose
    distance is ``<= unsure_dist`` exactly ``s < S_unsure`` (the distance is non-decreasing
    in ``s``)."""
    r32 = np.float32(res)
    # from an estimate, down while the one below is not inside, then up while inside: the
    # first one not inside, as counting up from 0 finds it (the test holds on a prefix)
    s_band = _sq_start(band_dist, res)
    while s_band > 0 and not np.float64(np.sqrt(np.float32(s_band - 1)) * r32) < band_dist:
        s_band -= 1
    while np.float64(np.sqrt(np.float32(s_band)) * r32) < band_dist and s_band < 2**30:
        s_band += 1
    s_unsure = _sq_start(unsure_dist, res)
    while s_unsure > 0 \
            and not np.float64(np.sqrt(np.float32(s_unsure - 1)) * r32) <= unsure_dist:
        s_unsure -= 1
    while np.float64(np.sqrt(np.float32(s_unsure)) * r32) <= unsure_dist \
            and s_unsure < 2**30:
        s_unsure += 1
    return s_band, s_unsure


@numba.njit(cache=True, nogil=True, inline="always")
def _sq_start(d: float, res: float) -> int:  # pragma: no cover - compiled
    """A start near the squared cell distance of ``d`` (m) for :func:`_sq_thresholds` (0 for
    a distance that is not a moderate positive number)."""
    c = d / res
    if not (c > 0.0 and c < 3.0e4):
        return 0
    return max(int(c * c) - 3, 0)


@numba.njit(cache=True, nogil=True)
def score_rollouts(vs: F64Array, ws: F64Array, sim_time: float, sim_granularity: float,
                   angular_sim_granularity: float, x0: float, y0: float, theta0: float,
                   data: U8Array, dist: F32Array, sq: I32Array, origin_x: float,
                   origin_y: float, res: float, lut_centre: U8Array, lut_outline: U8Array,
                   coarse_x: F32Array, coarse_y: F32Array, fine_x: F32Array,
                   fine_y: F32Array, band_dist: float, unsure_dist: float,
                   path_x: IntArray, path_y: IntArray, remaining: F64Array,
                   pdist_scale: float, gdist_scale: float, occdist_scale: float,
                   n_prunable: int, off_x: int = 0, off_y: int = 0, win_w: int = -1,
                   win_h: int = -1
                   ) -> tuple[F64Array, F64Array, F64Array, F64Array, IntArray]:
    """``DwaPlanner._evaluate`` in one pass: roll out every (v, w) candidate from the pose
    (x0, y0, theta0) and score it; returns ``(cost, x_end, y_end, th_end, n)`` (cost
    ``COLLISION`` = -1 for a rollout that hits something, ``inf`` for a pruned one, see
    below; ``n`` its step count).

    Rollout ``r`` has ``n = max(int(max(|v| T / sim_granularity, |w| /
    angular_sim_granularity) + 0.5), 1)`` points at t = k T / n, k = 0 .. n - 1 (closed-form
    arcs, straight lines for ``|w| < 1e-9``). The point at k = 0 is the current pose, shared
    by every rollout and not checked for collision (unless a rollout has only that point).
    The headings' sin/cos come from one rotation per step (angle addition: ``(c, s) <- (c cos
    dphi - s sin dphi, s cos dphi + c sin dphi)`` from the pose's, with ``dphi = w T / n``):
    ~2 ulp of error per step (< 1e-14 after the <= 50 steps of a rollout), where a sin and a
    cos per point cost ~25 ns each, ~0.13 ms per call (a documented numerical change; the
    heading itself, ``theta0 + w t``, is computed as before). Then per point, as before: the
    centre cell's cost (collision if inscribed / lethal / unknown or off the grid) and the
    inflation cost of its obstacle distance minus the inscribed radius; within
    ``band_dist`` of an obstacle the coarse footprint outline on the distance field and,
    within ``unsure_dist``, the fine outline cell by cell (lethal / unknown = collision). The
    distances are read as squared cell distances ``sq`` and compared with integer thresholds
    (:func:`_sq_thresholds`): exact, as a costmap's ``dist`` is ``sqrt(float32(sq)) *
    float32(res)`` cell by cell (``inf`` where ``sq`` is ``SQ_FAR``), a non-decreasing
    function of ``sq``, so the smallest distance is that of the smallest ``sq`` (``dist``
    itself is no longer read). A
    rollout stops being costed at its first collision. The cost is ``A + occdist_scale *
    occ`` with ``A = pdist_scale * path_dist + gdist_scale * goal_dist`` of its last point's
    cell (:func:`path_distances`).

    Branch and bound over the first ``n_prunable`` rollouts (the forward candidates, of
    which the planner only wants the cheapest valid one, first on ties, and its cost): their
    end points and ``A`` come first (cheap), then they are costed in increasing ``A`` (first
    on ties: taken one at a time from a binary heap on (A, index)); as the cost is ``A`` plus
    ``occdist_scale * occ`` and ``occ`` is at least point 0's cost (which counts for every
    rollout), and rounding is monotone, a rollout whose ``A + occdist_scale * occ0``
    exceeds the lowest valid cost found so far cannot be the cheapest and is not costed (its
    cost is ``inf``), nor is any after it (their ``A`` is no lower); likewise one whose ``A +
    occdist_scale * occ`` exceeds it part-way (``occ`` only grows along the rollout) stops
    being costed there (``inf``: it is dearer, or a collision). The cheapest valid rollout,
    its index and its cost are exactly those of costing all of them (~7 of 260 forward
    candidates are costed on the sim_maze route). The other rollouts are always costed (an
    always-costed one with the same (v, w) as an earlier one, e.g. rotations clamped to
    ``+-min_in_place``, gets that one's results).

    Work shared exactly: one heading chain per (turn rate, step count) (bit for bit the same
    recurrence), the path distances once per distinct end cell (:func:`path_distances_packed`),
    each costed rollout's cells (divisions, floors, bounds, flat indices) and the outline
    indices in loops LLVM vectorises, float32 floors through float64 (an inline round, not a
    call to libm's ``floorf``; the float64 value of a float32 is exact).

    The window may be a part of larger arrays: window cell (ix, iy), ``0 <= ix < win_w``,
    ``0 <= iy < win_h``, is array cell ``[iy + off_y, ix + off_x]`` (``win_w = -1``: the
    whole arrays); the caller guarantees the window lies inside the arrays (a padded static
    map, :meth:`Costmap.window_source`), so this equals scoring on a copy of the window.

    One flat loop on purpose: a per-point helper function costs ~10x more (every call
    increments and decrements the reference counts of the arrays it is passed). ``data``
    and ``sq`` must have one shape of fewer than 2**31 cells (int32 flat indices).
    """
    h, w = data.shape
    if win_w >= 0:
        h, w = win_h, win_w
    s_band, s_unsure = _sq_thresholds(res, band_dist, unsure_dist)
    # outline points lie within ``reach`` cells of their pose: their cells within
    # ``margin`` of the centre cell
    reach = 0.0
    for q in range(coarse_x.size):
        reach = max(reach, abs(float(coarse_x[q])), abs(float(coarse_y[q])))
    for q in range(fine_x.size):
        reach = max(reach, abs(float(fine_x[q])), abs(float(fine_y[q])))
    margin = math.ceil(reach * math.sqrt(2.0)) + 2
    # Flat views for the outline look-ups of poses well inside the window: one int32 index
    # per outline point, computed in a loop LLVM vectorises, then the look-ups.
    if data.shape[0] != sq.shape[0] or data.shape[1] != sq.shape[1] or data.size >= 2**31:
        raise ValueError("data and sq must have one shape of fewer than 2**31 cells")
    data_f = np.ascontiguousarray(data).reshape(data.size)
    sq_f = np.ascontiguousarray(sq).reshape(sq.size)
    stride = float(data.shape[1])
    flat_off = off_y * data.shape[1] + off_x
    nco = coarse_x.size
    nfi = fine_x.size
    idx = np.empty(max(nco, nfi), dtype=np.int32)
    nr = vs.size
    nl_c = lut_centre.size - 1
    nl_o = lut_outline.size - 1
    inv = 1.0 / res
    sin0 = math.sin(theta0)
    cos0 = math.cos(theta0)
    npr = min(max(n_prunable, 0), nr)
    cost = np.empty(nr, dtype=np.float64)
    x_end = np.empty(nr, dtype=np.float64)
    y_end = np.empty(nr, dtype=np.float64)
    th_end = np.empty(nr, dtype=np.float64)
    n = np.empty(nr, dtype=np.intp)
    first = np.empty(nr + 1, dtype=np.intp)
    last_ix = np.empty(nr, dtype=np.intp)
    last_iy = np.empty(nr, dtype=np.intp)
    same_as = np.empty(nr, dtype=np.intp)
    # Rollouts with the same turn rate (bit for bit) and step count have the same headings
    # (the same step angle, the same recurrence): one stored chain for them all (the forward
    # candidates of one turn rate at speeds of the same step count; ~80 chains for 260).
    wbits = np.ascontiguousarray(ws).view(np.int64)
    hbits = 4
    while (1 << hbits) < 2 * nr:
        hbits += 1
    hmask = (1 << hbits) - 1
    slot_r = np.full(1 << hbits, -1, dtype=np.intp)
    multi = False
    total = 0
    for r in range(nr):
        a = abs(vs[r]) * sim_time / sim_granularity
        b = abs(ws[r]) / angular_sim_granularity
        m = int((a if a > b else b) + 0.5)
        n[r] = m if m > 1 else 1
        if n[r] > 1:
            multi = True
        hv = (np.uint64(wbits[r]) + np.uint64(n[r])) * np.uint64(0x9E3779B97F4A7C15)
        slot = np.int64(hv >> np.uint64(64 - hbits))
        while True:
            q = slot_r[slot]
            if q < 0:
                slot_r[slot] = r
                first[r] = total  # its stored points k = 1 .. n - 1
                total += n[r] - 1
                break
            if wbits[q] == wbits[r] and n[q] == n[r]:
                first[r] = first[q]
                break
            slot = (slot + 1) & hmask
        # An always-costed rollout with the same (v, w) as an earlier one (the rotations in
        # place clamped to +-min_in_place) has the same points, end and cost: not redone.
        same_as[r] = r
        if r >= npr:
            for q in range(npr, r):
                if same_as[q] == q and vs[q] == vs[r] and wbits[q] == wbits[r] \
                        and math.copysign(1.0, vs[q]) == math.copysign(1.0, vs[r]):
                    same_as[r] = q
                    break
    first[nr] = total
    # A forward candidate with the same (v, w) as an earlier one (all speeds are one when
    # the dynamic window has v_min = v_max, e.g. after turning in place) has the same points,
    # end and A; it comes right after that one in the costing order, whose outcome then gives
    # its own (see the costing loop), without costing it again.
    vbits = np.ascontiguousarray(vs).view(np.int64)
    slot_r[:] = -1
    for r in range(npr):
        hv = (np.uint64(vbits[r]) * np.uint64(0x632BE59BD9B4E019) + np.uint64(wbits[r])) \
            * np.uint64(0x9E3779B97F4A7C15)
        slot = np.int64(hv >> np.uint64(64 - hbits))
        while True:
            q = slot_r[slot]
            if q < 0:
                slot_r[slot] = r
                break
            if vbits[q] == vbits[r] and wbits[q] == wbits[r]:
                same_as[r] = q
                break
            slot = (slot + 1) & hmask
    # Headings (cos, sin) of every point by the recurrence, once per chain, kept for the
    # costing; then the end points.
    c_pt = np.empty(total, dtype=np.float64)
    s_pt = np.empty(total, dtype=np.float64)
    done = np.zeros(total + 1, dtype=np.bool_)  # per chain, at its first point's slot
    for r in range(nr):
        q = same_as[r]
        if q != r:
            x_end[r] = x_end[q]
            y_end[r] = y_end[q]
            th_end[r] = th_end[q]
            last_ix[r] = last_ix[q]
            last_iy[r] = last_iy[q]
            continue
        v = vs[r]
        wr = ws[r]
        step = sim_time / n[r]
        straight = abs(wr) < 1e-9
        vw = v / (1.0 if straight else wr)
        f0 = first[r] - 1
        if n[r] > 1 and not done[first[r]]:
            done[first[r]] = True
            dphi = wr * step
            cd = math.cos(dphi)
            sd = math.sin(dphi)
            c_th = cos0
            s_th = sin0
            for k in range(1, n[r]):
                c_th, s_th = _rotate(c_th, s_th, cd, sd)
                c_pt[f0 + k] = c_th
                s_pt[f0 + k] = s_th
        x = x0
        y = y0
        th = theta0
        if n[r] > 1:
            t = float(n[r] - 1) * step
            th = theta0 + wr * t
            x, y = _arc_point(straight, v, vw, t, x0, y0, cos0, sin0, c_pt[f0 + n[r] - 1],
                              s_pt[f0 + n[r] - 1])
        x_end[r] = x
        y_end[r] = y
        th_end[r] = th
        last_ix[r] = _cell_of(x - origin_x, inv, res)
        last_iy[r] = _cell_of(y - origin_y, inv, res)
    # The path distances of each distinct end cell (~30 for 281 rollouts) once.
    slot_r[:] = -1
    ux = np.empty(nr, dtype=np.intp)
    uy = np.empty(nr, dtype=np.intp)
    uid = np.empty(nr, dtype=np.intp)
    nu = 0
    for r in range(nr):
        ex = last_ix[r]
        ey = last_iy[r]
        hv = (np.uint64(ex) * np.uint64(0x632BE59BD9B4E019) + np.uint64(ey)) \
            * np.uint64(0x9E3779B97F4A7C15)
        slot = np.int64(hv >> np.uint64(64 - hbits))
        while True:
            u = slot_r[slot]
            if u < 0:
                slot_r[slot] = nu
                ux[nu] = ex
                uy[nu] = ey
                uid[r] = nu
                nu += 1
                break
            if ux[u] == ex and uy[u] == ey:
                uid[r] = u
                break
            slot = (slot + 1) & hmask
    pd, gd = path_distances_packed(ux[:nu], uy[:nu], path_x, path_y, remaining)
    base = np.empty(nr, dtype=np.float64)
    for r in range(nr):
        base[r] = pdist_scale * pd[uid[r]] + gdist_scale * gd[uid[r]]
    # Costing order: point 0, the always-costed rollouts, then the prunable ones by
    # increasing A, first on ties (a stable sort's order), taken one at a time from a binary
    # heap on (A, index): once one of them cannot be the cheapest, none of the rest can
    # (their A is no lower, the bound no higher), so most of them are never ordered.
    n_fixed = nr + 1 - npr
    order = np.empty(n_fixed, dtype=np.intp)
    order[0] = -1  # the shared point k = 0 (the current pose) first
    for i in range(nr - npr):
        order[1 + i] = npr + i
    heap = np.empty(npr, dtype=np.intp)
    has_nan = False
    for i in range(npr):
        heap[i] = i
        if base[i] != base[i]:
            has_nan = True
    if has_nan:  # (no order for a heap: numpy's stable sort, taken in turn)
        heap[:] = np.argsort(base[:npr], kind="mergesort")[::-1]
    else:
        for i in range(npr // 2 - 1, -1, -1):
            _sift_down(heap, npr, i, base)
    hsize = npr
    bound = np.inf
    h0 = False
    o0 = 0.0
    outcome = np.zeros(nr, dtype=np.int8)  # costed: 1 valid, 2 collided, 3 cut
    orr_hit = np.empty(nr, dtype=np.float64)
    # Per rollout, its points' cells first (a loop LLVM vectorises: divisions, floors,
    # bounds, flat indices, the outline's float32 inputs), then the look-ups and the logic.
    kbuf = 1
    for r in range(nr):
        kbuf = max(kbuf, n[r])
    xb = np.empty(kbuf, dtype=np.float64)
    yb = np.empty(kbuf, dtype=np.float64)
    cb = np.empty(kbuf, dtype=np.float64)
    sb = np.empty(kbuf, dtype=np.float64)
    fidx = np.empty(kbuf, dtype=np.int32)
    inner_b = np.empty(kbuf, dtype=np.bool_)
    gxb = np.empty(kbuf, dtype=np.float32)
    gyb = np.empty(kbuf, dtype=np.float32)
    csb = np.empty(kbuf, dtype=np.float32)
    snb = np.empty(kbuf, dtype=np.float32)
    wf = float(w)
    hf = float(h)
    mf = float(margin)
    off_xf = float(off_x)
    off_yf = float(off_y)
    oi = 0
    while True:
        if oi < n_fixed:
            r = order[oi]
            oi += 1
        elif hsize > 0:
            hsize -= 1
            if has_nan:
                r = heap[hsize]
            else:
                r = heap[0]
                if hsize > 0:
                    heap[0] = heap[hsize]
                    _sift_down(heap, hsize, 0, base)
        else:
            break
        if r < 0:
            m = 1  # the shared point k = 0 (the current pose)
            xb[0] = x0
            yb[0] = y0
            cb[0] = cos0
            sb[0] = sin0
        else:
            q = same_as[r]
            if q != r and r >= npr:  # costed before (an always-costed one comes in order)
                cost[r] = cost[q]
                continue
            # its cost is at least A + occdist_scale * (point 0's cost), as point 0's cost
            # counts for every rollout: if that exceeds the bound it cannot be the cheapest
            if r < npr and base[r] + occdist_scale * o0 > bound:
                cost[r] = np.inf
                for i in range(hsize):  # the rest: no lower A
                    cost[heap[i]] = np.inf
                break
            if q != r and outcome[q] > 0:
                # a forward duplicate of q, costed before it (same A, lower index) with a
                # bound no lower: costing it would follow q's points with this bound. Valid
                # q of cost C: C if C <= bound (never cut), else cut (inf). Collided q:
                # cut before the collision (inf) if the running maximum then, with this
                # bound, exceeds it, else the same collision (-1). Cut q: cut too (inf).
                if outcome[q] == 1:
                    cost[r] = cost[q] if cost[q] <= bound else np.inf
                elif outcome[q] == 2:
                    cost[r] = np.inf if base[r] + occdist_scale * orr_hit[q] > bound else -1.0
                else:
                    cost[r] = np.inf
                continue
            m = n[r] - 1  # the points k = 1 .. n - 1
            v = vs[r]
            wr = ws[r]
            step = sim_time / n[r]
            f0 = first[r]
            if abs(wr) < 1e-9:  # a straight line
                for j in range(m):
                    vt = v * (float(j + 1) * step)
                    xb[j] = x0 + vt * cos0
                    yb[j] = y0 + vt * sin0
                    cb[j] = c_pt[f0 + j]
                    sb[j] = s_pt[f0 + j]
            else:
                vw = v / wr
                for j in range(m):
                    c_th = c_pt[f0 + j]
                    s_th = s_pt[f0 + j]
                    xb[j] = x0 + vw * (s_th - sin0)
                    yb[j] = y0 - vw * (c_th - cos0)
                    cb[j] = c_th
                    sb[j] = s_th
        for j in range(m):
            ixf = np.floor((xb[j] - origin_x) / res)
            iyf = np.floor((yb[j] - origin_y) / res)
            ins = (ixf >= 0.0) & (ixf < wf) & (iyf >= 0.0) & (iyf < hf)
            fl = np.int32((iyf + off_yf) * stride + (ixf + off_xf))
            fidx[j] = fl if ins else np.int32(-1)
            inner_b[j] = (ixf >= mf) & (ixf < wf - mf) & (iyf >= mf) & (iyf < hf - mf)
            gxb[j] = np.float32((xb[j] - origin_x) * inv)
            gyb[j] = np.float32((yb[j] - origin_y) * inv)
            csb[j] = np.float32(cb[j])
            snb[j] = np.float32(sb[j])
        hr = h0
        orr = o0
        cut = False
        for j in range(m):
            if hr and r >= 0:
                break
            fi = fidx[j]
            if fi >= 0:
                c = int(data_f[fi])
                s = int(sq_f[fi])
            else:
                c = 255
                s = 0
            hp = c >= 253
            o = float(c)
            lc = float(lut_centre[min(s, nl_c)])
            if lc > o:
                o = lc
            if not hp and s < s_band:  # dist < band_dist
                gx = gxb[j]
                gy = gyb[j]
                cs = csb[j]
                sn = snb[j]
                smin = 2**31 - 1
                # far enough inside the window, every outline cell is in it: no bounds
                # tests, flat indices
                inner = inner_b[j]
                if inner:
                    for q in range(nco):
                        fx = gx + (cs * coarse_x[q] - sn * coarse_y[q])
                        fy = gy + (sn * coarse_x[q] + cs * coarse_y[q])
                        idx[q] = np.int32(np.floor(np.float64(fy)) * stride
                                          + np.floor(np.float64(fx)))
                    for q in range(nco):
                        sqq = int(sq_f[flat_off + idx[q]])
                        if sqq < smin:
                            smin = sqq
                else:
                    for q in range(nco):
                        jx = math.floor(np.float64(gx + (cs * coarse_x[q] - sn * coarse_y[q])))
                        jy = math.floor(np.float64(gy + (sn * coarse_x[q] + cs * coarse_y[q])))
                        sqq = int(sq[jy + off_y, jx + off_x]) \
                            if 0 <= jx < w and 0 <= jy < h else 0
                        if sqq < smin:
                            smin = sqq
                            if smin == 0:  # nothing is lower
                                break
                lo = float(lut_outline[min(smin, nl_o)])
                if lo > o:
                    o = lo
                if smin < s_unsure:  # the smallest outline distance <= unsure_dist
                    fmax = 0
                    if inner:
                        for q in range(nfi):
                            fx = gx + (cs * fine_x[q] - sn * fine_y[q])
                            fy = gy + (sn * fine_x[q] + cs * fine_y[q])
                            idx[q] = np.int32(np.floor(np.float64(fy)) * stride
                                              + np.floor(np.float64(fx)))
                        for q in range(nfi):
                            cq = int(data_f[flat_off + idx[q]])
                            if cq > fmax:
                                fmax = cq
                        if fmax >= 254:  # lethal or unknown under the outline: a collision
                            hp = True
                    else:
                        for q in range(nfi):
                            jx = math.floor(np.float64(gx + (cs * fine_x[q] - sn * fine_y[q])))
                            jy = math.floor(np.float64(gy + (sn * fine_x[q] + cs * fine_y[q])))
                            cq = int(data[jy + off_y, jx + off_x]) \
                                if 0 <= jx < w and 0 <= jy < h else 255
                            if cq > fmax:
                                fmax = cq
                            if cq >= 254:  # lethal or unknown under the outline: a collision
                                hp = True
                                if r >= 0:  # (point 0's cost counts for every row: finish it)
                                    break
                    if fmax > o:
                        o = float(fmax)
            if r < 0:
                h0 = hp and not multi
                o0 = o
            elif hp:
                hr = True
            elif o > orr:
                orr = o
                if r < npr and base[r] + occdist_scale * orr > bound:
                    cut = True  # its cost can only grow: it cannot be the cheapest
                    break
        if r >= 0:
            if cut:
                cost[r] = np.inf
                outcome[r] = 3
            elif hr:
                cost[r] = -1.0
                outcome[r] = 2
                orr_hit[r] = orr  # the running maximum when it collided
            else:
                cost[r] = base[r] + occdist_scale * orr
                outcome[r] = 1
                if r < npr and cost[r] < bound:
                    bound = cost[r]
    return cost, x_end, y_end, th_end, n


@numba.njit(cache=True, nogil=True)
def rollout_trajectory(v: float, w: float, n: int, kmax: int, sim_time: float, x0: float,
                       y0: float, theta0: float) -> F64Array:  # pragma: no cover - compiled
    """(kmax, 3) x, y, theta of one rollout as :func:`score_rollouts` computes its points
    (the same recurrence); a rollout shorter than ``kmax`` repeats its last point."""
    out = np.empty((kmax, 3), dtype=np.float64)
    sin0 = math.sin(theta0)
    cos0 = math.cos(theta0)
    step = sim_time / n
    straight = abs(w) < 1e-9
    vw = v / (1.0 if straight else w)
    cd = math.cos(w * step)
    sd = math.sin(w * step)
    c_th = cos0
    s_th = sin0
    x = x0
    y = y0
    th = theta0
    for k in range(kmax):
        if k > 0 and k < n:
            t = float(k) * step
            th = theta0 + w * t
            c_th, s_th = _rotate(c_th, s_th, cd, sd)
            x, y = _arc_point(straight, v, vw, t, x0, y0, cos0, sin0, c_th, s_th)
        out[k, 0] = x
        out[k, 1] = y
        out[k, 2] = th
    return out


@numba.njit(cache=True, nogil=True)
def path_distances_along(qx: IntArray, qy: IntArray, px: IntArray, py: IntArray,
                         remaining: F64Array) -> tuple[F64Array, F64Array]:  # pragma: no cover
    """:func:`path_distances` (the same values) for a path whose ``remaining`` lengths are at
    least the 4-connected lengths between its cells (as :func:`path_cells` makes them: the
    sums of the L1 steps; checked, else :func:`path_distances`). Then for a query at
    distance ``D`` from path cell j, a later cell i is at least ``D - (remaining[j] -
    remaining[i])`` away (triangle inequality), so every cell before the first i with
    ``remaining[j] - remaining[i] >= D - best`` is farther than the nearest one found so
    far and is skipped: near the path (the DWA's end points) most of a long path is."""
    npath = px.size
    for j in range(npath - 1):
        step = abs(px[j + 1] - px[j]) + abs(py[j + 1] - py[j])
        if not remaining[j] - remaining[j + 1] >= step:
            return path_distances(qx, qy, px, py, remaining)
    nq = qx.size
    pd = np.empty(nq, dtype=np.float64)
    gd = np.empty(nq, dtype=np.float64)
    for i in range(nq):
        x = qx[i]
        y = qy[i]
        best = np.int64(2**62)
        bj = -1
        j = 0
        while j < npath:
            m = abs(x - px[j]) + abs(y - py[j])
            if m <= best:  # the last of the nearest
                best = m
                bj = j
                j += 1
                continue
            # skip to the first cell that could be as near as ``best`` (strictly decreasing
            # ``remaining``: a short forward scan)
            need = float(m - best)
            rj = remaining[j]
            j += 1
            while j < npath and rj - remaining[j] < need:
                j += 1
        pd[i] = float(best)
        gd[i] = float(best) + remaining[bj]
    return pd, gd


@numba.njit(cache=True, nogil=True)
def _may_be_nearest(qx: IntArray, qy: IntArray, px: IntArray, py: IntArray
                    ) -> BoolArray:  # pragma: no cover - compiled
    """Which path cells (px, py) may be the 4-connected nearest of some query cell (qx, qy)
    (at least one query): a cell farther from the queries' bounding box than some cell is from
    all its corners is strictly farther than that one from every query, so never nearest."""
    x0 = qx.min()
    x1 = qx.max()
    y0 = qy.min()
    y1 = qy.max()
    npath = px.size
    far_min = np.int64(2**62)
    for j in range(npath):
        f = max(abs(px[j] - x0), abs(px[j] - x1)) + max(abs(py[j] - y0), abs(py[j] - y1))
        if f < far_min:
            far_min = f
    keep = np.empty(npath, dtype=np.bool_)
    for j in range(npath):
        near = max(max(x0 - px[j], px[j] - x1), 0) + max(max(y0 - py[j], py[j] - y1), 0)
        keep[j] = near <= far_min
    return keep


@numba.njit(cache=True, nogil=True)
def path_distances_packed(qx: IntArray, qy: IntArray, px: IntArray, py: IntArray,
                          remaining: F64Array) -> tuple[F64Array, F64Array]:  # pragma: no cover
    """:func:`path_distances` (the same values), brute force over every path cell with one
    int32 key per (query, cell): ``m * 65536 + (65535 - j)`` for the 4-connected distance
    ``m`` to cell ``j``, whose minimum is the nearest cell, the last one on ties; a min
    reduction over contiguous int32 arrays, which LLVM vectorises (8 lanes with AVX2), so
    all of a DWA call's ~280 end points cost a few us. Falls back to :func:`path_distances`
    when a key could overflow (more than 65535 cells, or coordinates spanning 32767 cells
    or more)."""
    npath = px.size
    nq = qx.size
    if npath == 0 or npath > 65535 or nq == 0:
        return path_distances(qx, qy, px, py, remaining)
    lo_x = min(qx.min(), px.min())
    hi_x = max(qx.max(), px.max())
    lo_y = min(qy.min(), py.min())
    hi_y = max(qy.max(), py.max())
    if (hi_x - lo_x) + (hi_y - lo_y) >= 32767:
        return path_distances(qx, qy, px, py, remaining)
    # Path cells that cannot be nearest to any query are left out (as path_distances does).
    # Coordinates relative to the lower corner: 0 .. 32766, so no int32 term overflows.
    keep = _may_be_nearest(qx, qy, px, py)
    kx = np.empty(npath, dtype=np.int32)
    ky = np.empty(npath, dtype=np.int32)
    kj = np.empty(npath, dtype=np.int32)
    nk = 0
    for j in range(npath):
        if keep[j]:
            kx[nk] = np.int32(px[j] - lo_x)
            ky[nk] = np.int32(py[j] - lo_y)
            kj[nk] = np.int32(65535 - j)
            nk += 1
    pd = np.empty(nq, dtype=np.float64)
    gd = np.empty(nq, dtype=np.float64)
    big = np.int32(65536)
    for i in range(nq):
        x = np.int32(qx[i] - lo_x)
        y = np.int32(qy[i] - lo_y)
        best = np.int32(2**31 - 1)
        for j in range(nk):
            m = np.int32(np.abs(np.int32(x - kx[j])) + np.abs(np.int32(y - ky[j])))
            k = np.int32(m * big + kj[j])
            best = min(best, k)
        m_best = best >> 16
        bj = 65535 - (best & 0xFFFF)
        pd[i] = float(m_best)
        gd[i] = float(m_best) + remaining[bj]
    return pd, gd


@numba.njit(cache=True, nogil=True)
def path_distances(qx: IntArray, qy: IntArray, px: IntArray, py: IntArray,
                   remaining: F64Array) -> tuple[F64Array, F64Array]:  # pragma: no cover
    """``DwaPlanner._distances`` (4-connected distance to the nearest path cell, the last one
    on ties, and that plus the path length from it to the local goal), the same pruning of
    path cells that cannot be nearest, as loops."""
    nq = qx.size
    npath = px.size
    keep = (_may_be_nearest(qx, qy, px, py) if nq > 0 and npath > 16
            else np.ones(npath, dtype=np.bool_))
    pd = np.empty(nq, dtype=np.float64)
    gd = np.empty(nq, dtype=np.float64)
    for i in range(nq):
        best = np.int64(2**62)
        bj = -1
        for j in range(npath):
            if not keep[j]:
                continue
            m = abs(qx[i] - px[j]) + abs(qy[i] - py[j])
            if m <= best:  # the last of the nearest
                best = m
                bj = j
        pd[i] = float(best)
        gd[i] = float(best) + remaining[bj]
    return pd, gd


@numba.njit(cache=True, nogil=True)
def local_path_span(path: F64Array, x: float, y: float, prune2: float, half2: float
                    ) -> tuple[int, int]:  # pragma: no cover - compiled
    """``DwaPlanner.local_path`` as a slice ``path[a:b]`` of the (N, 2) path (m): from the
    first point closer than ``sqrt(prune2)`` to (x, y) (else the first point), the first run
    of points within ``sqrt(half2)``; (0, 0) if there is none. Squared distances as numpy's
    ``(px - x) ** 2 + (py - y) ** 2``."""
    n = path.shape[0]
    start = 0
    for i in range(n):
        dx = path[i, 0] - x
        dy = path[i, 1] - y
        if dx * dx + dy * dy < prune2:
            start = i
            break
    a = -1
    for i in range(start, n):
        dx = path[i, 0] - x
        dy = path[i, 1] - y
        inside = dx * dx + dy * dy <= half2
        if a < 0:
            if inside:
                a = i
        elif not inside:
            return a, i
    if a < 0:
        return 0, 0
    return a, n


@numba.njit(cache=True, nogil=True)
def local_path_cells(path: F64Array, a: int, b: int, origin_x: float, origin_y: float,
                     res: float, width: int, height: int
                     ) -> tuple[IntArray, F64Array]:  # pragma: no cover - compiled
    """``DwaPlanner._path_cells(path[a:b], window)``: the polyline's arc lengths (``np.cumsum``
    of ``np.hypot`` of ``np.diff``: sequential sums, C ``hypot``), :func:`densify` to
    ``res / 2``, then :func:`path_cells` in the window (origin, cells)."""
    m = b - a
    px = np.empty(m, dtype=np.float64)
    py = np.empty(m, dtype=np.float64)
    for i in range(m):
        px[i] = path[a + i, 0]
        py[i] = path[a + i, 1]
    if m > 1:
        s = np.empty(m, dtype=np.float64)
        s[0] = 0.0
        acc = 0.0
        for i in range(1, m):
            h = math.hypot(px[i] - px[i - 1], py[i] - py[i - 1])
            acc = h if i == 1 else acc + h
            s[i] = acc
        px, py = densify(s, px, py, res / 2.0)
    return path_cells(px, py, origin_x, origin_y, res, width, height)


@numba.njit(cache=True, nogil=True)
def dwa_plan(path: F64Array, x0: float, y0: float, theta0: float, v: float, w: float,
             prune2: float, half2: float, data: U8Array, dist: F32Array, sq: I32Array,
             off_x: int, off_y: int, win_w: int, win_h: int, origin_x: float,
             origin_y: float, res: float, par: F64Array, nv: int, nw: int, forward: bool,
             stuck_left: bool, stuck_right: bool, lut_centre: U8Array, lut_outline: U8Array,
             coarse_x: F32Array, coarse_y: F32Array, fine_x: F32Array, fine_y: F32Array
             ) -> tuple[int, int, int, int, int, int, int, float, float, float, float, float,
                        float, float, float, float, float, int, int]:  # pragma: no cover
    """``DwaPlanner.compute``'s forward part in one call, the same values as the Python code
    it replaces (:meth:`DwaPlanner._compute_reference`): the local path
    (:func:`local_path_span`) and its window cells (:func:`local_path_cells`), the dynamic
    window, the candidates (:func:`dwa_candidates`), their scores (:func:`score_rollouts`,
    branch and bound over the forward ones), the best forward candidate and the rotations'
    rule (look-ahead points ``x + L cos(th)``, ``y + L sin(th)`` with the C library's cos / sin,
    what numpy's float64 cos / sin compute here).

    ``par`` = (sim_time, sim_granularity, angular_sim_granularity, band_dist, unsure_dist,
    pdist_scale, gdist_scale, occdist_scale, dt, max_vel_x, min_vel_x, acc_lim_x,
    max_vel_theta, min_vel_theta, acc_lim_theta, min_in_place_vel_theta, escape_vel,
    heading_lookahead). Returns ``(status, best, n_candidates, n_valid, n_pruned, n_best,
    kmax, best_v, best_w, best_cost, escape_cost, lg_x, lg_y, v_min, v_max, w_min, w_max,
    nf, escape_index)``; status 0 = no path point in the window, 1 = none of its cells in
    the window (both "no_path"), 2 = scored (``best`` = -1 if nothing valid).
    """
    sim_time = par[0]
    a, b = local_path_span(path, x0, y0, prune2, half2)
    z = 0.0
    if b <= a:
        return 0, -1, 0, 0, 0, 0, 0, z, z, z, z, z, z, z, z, z, z, 0, 0
    cells, remaining = local_path_cells(path, a, b, origin_x, origin_y, res, win_w, win_h)
    if cells.shape[0] == 0:
        return 1, -1, 0, 0, 0, 0, 0, z, z, z, z, z, z, z, z, z, z, 0, 0
    lgx = path[b - 1, 0]
    lgy = path[b - 1, 1]
    d_goal = math.hypot(lgx - x0, lgy - y0)
    dt = par[8]
    v_max = max(min(par[9], d_goal / sim_time, v + par[11] * dt), par[10])
    v_min = max(par[10], v - par[11] * dt)
    w_max = min(par[12], w + par[14] * dt)
    w_min = max(par[13], w - par[14] * dt)
    dv = (v_max - v_min) / (nv - 1)
    dw = (w_max - w_min) / (nw - 1)
    vs, ws, raw = dwa_candidates(v_min, dv, nv, w_min, dw, nw, forward, par[15], par[16])
    nr = vs.size
    nf = nr - nw - 1
    path_x = np.ascontiguousarray(cells[:, 0])
    path_y = np.ascontiguousarray(cells[:, 1])
    cost, x_end, y_end, th_end, n = score_rollouts(
        vs, ws, sim_time, par[1], par[2], x0, y0, theta0, data, dist, sq, origin_x,
        origin_y, res, lut_centre, lut_outline, coarse_x, coarse_y, fine_x, fine_y, par[3],
        par[4], path_x, path_y, remaining, par[5], par[6], par[7], nf, off_x, off_y, win_w,
        win_h)
    n_pruned = 0
    n_valid = 0
    for i in range(nr - 1):
        ci = cost[i]
        if ci == np.inf:
            n_pruned += 1
        elif ci >= 0.0:
            n_valid += 1
    best = -1
    any_valid = False
    for i in range(nf):
        if cost[i] >= 0.0:
            any_valid = True
            break
    if nf > 0 and any_valid:
        bv = np.inf
        best = 0
        for i in range(nf):
            ci = cost[i] if cost[i] >= 0.0 else np.inf
            if ci < bv:
                bv = ci
                best = i
    # Rotations: look-ahead points, their goal distances, the original's rule.
    lix = np.empty(nw, dtype=np.intp)
    liy = np.empty(nw, dtype=np.intp)
    hl = par[17]
    for j in range(nw):
        r = nf + j
        lx = x_end[r] + hl * math.cos(th_end[r])
        ly = y_end[r] + hl * math.sin(th_end[r])
        lix[j] = math.floor((lx - origin_x) / res)
        liy[j] = math.floor((ly - origin_y) / res)
    ahead = path_distances_packed(lix, liy, path_x, path_y, remaining)[1]
    best_cost = cost[best] if best >= 0 else -1.0
    j0 = -1
    for j in range(nw):
        rc = cost[nf + j]
        l_in = 0 <= lix[j] < win_w and 0 <= liy[j] < win_h
        allowed = (raw[j] < 0.0 and not stuck_left) or (raw[j] > 0.0 and not stuck_right)
        elig = rc >= 0.0 and l_in and allowed
        if elig and j0 < 0 and (rc <= best_cost or best < 0):
            j0 = j
    if j0 >= 0:
        bj = -1
        bv = np.inf
        for j in range(nw):
            rc = cost[nf + j]
            l_in = 0 <= lix[j] < win_w and 0 <= liy[j] < win_h
            allowed = (raw[j] < 0.0 and not stuck_left) or (raw[j] > 0.0 and not stuck_right)
            ca = ahead[j] if (rc >= 0.0 and l_in and allowed and j >= j0) else np.inf
            if bj < 0 or ca < bv:
                bv = ca
                bj = j
        best = nf + bj
    kmax = 1
    for i in range(nr):
        if n[i] > kmax:
            kmax = n[i]
    e = nr - 1
    bvel = vs[best] if best >= 0 else 0.0
    bw = ws[best] if best >= 0 else 0.0
    bc = cost[best] if best >= 0 else -1.0
    nb = n[best] if best >= 0 else n[e]
    return (2, best, nr, n_valid, n_pruned, nb, kmax, bvel, bw, bc, cost[e], lgx, lgy, v_min,
            v_max, w_min, w_max, nf, e)


def warm_up() -> float:
    """Compile (or load from the cache) every kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    squared_edt(np.zeros((2, 2), dtype=np.bool_))
    z64, z32 = np.zeros(1), np.zeros(1, dtype=np.float32)
    i1 = np.ones(1, dtype=np.intp)
    lut = np.zeros(2, dtype=np.uint8)
    score_rollouts(z64, z64, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, np.zeros((2, 2), dtype=np.uint8),
                   np.zeros((2, 2), dtype=np.float32), np.zeros((2, 2), dtype=np.int32),
                   0.0, 0.0, 1.0, lut, lut, z32, z32, z32, z32, 1.0, 1.0, i1, i1, z64,
                   1.0, 1.0, 1.0, 1, 0, 0, -1, -1)
    path2 = np.zeros((2, 2))
    dwa_plan(path2, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 4.0, np.zeros((2, 2), dtype=np.uint8),
             np.zeros((2, 2), dtype=np.float32), np.zeros((2, 2), dtype=np.int32), 0, 0, 2, 2,
             0.0, 0.0, 1.0, np.ones(18), 2, 2, True, False, False, lut, lut, z32, z32, z32, z32)
    local_path_span(path2, 0.0, 0.0, 1.0, 1.0)
    local_path_cells(path2, 0, 2, 0.0, 0.0, 1.0, 2, 2)
    rollout_trajectory(0.1, 0.1, 2, 3, 1.0, 0.0, 0.0, 0.0)
    path_distances(i1, i1, i1, i1, z64)
    path_distances_along(i1, i1, i1, i1, z64)
    path_distances_packed(i1, i1, i1, i1, z64)
    b2 = np.zeros((2, 2), dtype=np.bool_)
    b2 = roll_window(b2, 1, 0)
    roll_into(b2, b2.copy(), 1, 0)
    compose_into(b2, b2, b2, 0, 0, True, b2.copy(), b2.copy())
    oyi, oxi, fx, fy = marked_in_laser_frame(b2, 1.0, 0.0, 0.0, 1.0, 0.0)
    clear_and_mark(b2, oyi, oxi, fx, fy, np.ones(2), np.zeros(2), 1.0, 1.0, 1.0, 0.0, 0.0,
                   0.0, 0.0, 0.0)
    clear_footprint(b2, 0, 1, 0, 1, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, np.zeros((1, 4)), 1.0)
    copy_if_changed(b2, b2.copy())
    compose_window(b2, b2, b2, 0, 0, True)
    path_cells(z64, z64, 0.0, 0.0, 1.0, 2, 2)
    densify(np.array([0.0, 1.0]), np.zeros(2), np.ones(2), 0.5)
    dwa_candidates(0.0, 0.1, 2, -1.0, 0.5, 3, True, 0.4, -0.1)
    costs_at(np.zeros((2, 2), dtype=np.uint8), 0.0, 0.0, 1.0, z64, z64)
    from ocu_server.nav import edt_kernels  # the costmaps' distance transform

    edt_kernels.warm_up()
    from ocu_server.nav.planner_kernels import warm_up_global  # planner, laser, particle filter
    warm_up_global()
    from ocu_server import polyline  # the plans of path frames and of the recorder

    polyline.warm_up()
    return time.perf_counter() - t0
