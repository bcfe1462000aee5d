"""Compiled (numba) inner loops of the simulated person's perception and steering.

Same rules as :mod:`ocu_server.nav.kernels`: only integer / comparison work and IEEE-exact
float arithmetic (+, -, *, /, floor, comparisons) plus ``math.hypot`` (numba calls the C
library's ``hypot``, the function ``np.hypot`` calls; tested bit for bit); the sines and
cosines of the beam angles stay numpy, except in the ``*_trig`` kernels, used only where
compiled trigonometry equals numpy's (:func:`ocu_server.sim.libm.compiled_trig_is_numpy`).
Each kernel reproduces the numpy expression it replaced
in :mod:`ocu_server.operators.human` / :mod:`ocu_server.operators.perception` exactly (kept
there as ``*_numpy`` references and tested against them in ``tests/test_operator_kernels.py``),
so trials stay bit-identical.

Compiled functions are cached on disk (``cache=True``); :func:`warm_up` compiles / loads them
(the human operator calls it once per process when it is built).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]
F32Array = npt.NDArray[np.float32]
IntArray = npt.NDArray[np.intp]
BoolArray = npt.NDArray[np.bool_]


@numba.njit(cache=True, nogil=True)
def nearest_index(path: F64Array, x: float, y: float) -> int:  # pragma: no cover - compiled
    """``argmin(hypot(path[:, 0] - x, path[:, 1] - y))`` (the first minimum; the first NaN if
    there is one, as ``np.argmin``)."""
    best = math.inf
    i0 = 0
    for k in range(path.shape[0]):
        d = math.hypot(path[k, 0] - x, path[k, 1] - y)
        if d != d:
            return k
        if k == 0 or d < best:
            best = d
            i0 = k
    return i0


@numba.njit(cache=True, nogil=True)
def first_at_least(path: F64Array, x: float, y: float, i0: int,
                   dist: float) -> int:  # pragma: no cover - compiled
    """The first index ``k >= i0`` with ``hypot(path[k] - (x, y)) >= dist``, -1 if none (the
    ``np.nonzero(d[i0:] >= dist)`` of pure pursuit's look-ahead point)."""
    for k in range(i0, path.shape[0]):
        if math.hypot(path[k, 0] - x, path[k, 1] - y) >= dist:
            return k
    return -1


@numba.njit(cache=True, nogil=True)
def min_clearance(dist: F32Array, ox: float, oy: float, res: float, path: F64Array, i0: int,
                  n: int) -> float:  # pragma: no cover - compiled
    """``min`` of the distance grid at the cells of ``path[i0:i0 + n]`` (0 off the grid; NaN
    if any is NaN), as ``Planners.clearance_at`` + ``np.min`` (at least one point)."""
    h, w = dist.shape
    out = math.inf
    for k in range(i0, min(i0 + n, path.shape[0])):
        ix = math.floor((path[k, 0] - ox) / res)
        iy = math.floor((path[k, 1] - oy) / res)
        v = float(dist[iy, ix]) if 0 <= ix < w and 0 <= iy < h else 0.0
        if v != v:
            return v
        if v < out:
            out = v
    return out


@numba.njit(cache=True, nogil=True, inline="always")
def _clear_cell(x: float, y: float, clearance: F64Array, ox: float, oy: float, res: float,
                margin: float) -> int:  # pragma: no cover - compiled
    """The flat code ``iy * width + ix`` of the map cell holding (x, y) (m) if it is on the
    map and its ``clearance`` exceeds ``margin``, else -1."""
    h, w = clearance.shape
    ix = math.floor((x - ox) / res)
    iy = math.floor((y - oy) / res)
    if 0 <= ix < w and 0 <= iy < h and clearance[iy, ix] > margin:
        return int(iy * w + ix)
    return -1


@numba.njit(cache=True, nogil=True)
def unmapped_points(r: F64Array, cos_a: F64Array, sin_a: F64Array, lx: float, ly: float,
                    r_limit: float, clearance: F64Array, ox: float, oy: float, res: float,
                    margin: float) -> tuple[F64Array, F64Array]:  # pragma: no cover
    """World points ``(lx + r cos a, ly + r sin a)`` of the beams with ``r < r_limit`` that
    fall on a map cell whose ``clearance`` exceeds ``margin`` (``PrivateMap.unmapped``), in
    beam order: what ``HumanOperator._unmapped_points`` keeps."""
    n = r.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    m = 0
    for k in range(n):
        if not r[k] < r_limit:
            continue
        x = lx + r[k] * cos_a[k]
        y = ly + r[k] * sin_a[k]
        if _clear_cell(x, y, clearance, ox, oy, res, margin) >= 0:
            xs[m] = x
            ys[m] = y
            m += 1
    return xs[:m].copy(), ys[:m].copy()


@numba.njit(cache=True, nogil=True)
def new_obstacle_cells(r: F64Array, cos_a: F64Array, sin_a: F64Array, lx: float, ly: float,
                       clearance: F64Array, ox: float, oy: float, res: float,
                       margin: float) -> IntArray:  # pragma: no cover - compiled
    """Flat cell codes (``iy * width + ix``, in beam order, repeats kept) of the points
    ``(lx + r cos a, ly + r sin a)`` on the map whose ``clearance`` exceeds ``margin``: the
    cells ``PrivateMap.observe`` counts as seen obstacles (before its ``np.unique``)."""
    n = r.shape[0]
    out = np.empty(n, dtype=np.intp)
    m = 0
    for k in range(n):
        x = lx + r[k] * cos_a[k]
        y = ly + r[k] * sin_a[k]
        c = _clear_cell(x, y, clearance, ox, oy, res, margin)
        if c >= 0:
            out[m] = c
            m += 1
    return out[:m].copy()


@numba.njit(cache=True, nogil=True)
def unmapped_points_trig(r: F64Array, theta0: float, inc: float, lx: float, ly: float,
                         r_limit: float, clearance: F64Array, ox: float, oy: float, res: float,
                         margin: float) -> tuple[F64Array, F64Array]:  # pragma: no cover
    """:func:`unmapped_points` with beam ``k`` at world angle ``theta0 + inc * k`` (the
    numpy form's ``theta0 + increment * arange(n)``), its ``cos`` / ``sin`` computed here and
    only for the beams with ``r < r_limit``."""
    n = r.shape[0]
    xs = np.empty(n)
    ys = np.empty(n)
    m = 0
    for k in range(n):
        if not r[k] < r_limit:
            continue
        a = theta0 + inc * float(k)
        x = lx + r[k] * math.cos(a)
        y = ly + r[k] * math.sin(a)
        if _clear_cell(x, y, clearance, ox, oy, res, margin) >= 0:
            xs[m] = x
            ys[m] = y
            m += 1
    return xs[:m].copy(), ys[:m].copy()


@numba.njit(cache=True, nogil=True)
def new_obstacle_cells_trig(r: F64Array, angles: F64Array, in_view: BoolArray, r_limit: float,
                            theta: float, lx: float, ly: float, clearance: F64Array, ox: float,
                            oy: float, res: float, margin: float) -> IntArray:  # pragma: no cover
    """:func:`new_obstacle_cells` of the beams ``in_view`` with ``r < r_limit`` (the numpy
    form's ``keep``), beam ``k`` at world angle ``theta + angles[k]``, its ``cos`` / ``sin``
    computed here."""
    n = r.shape[0]
    out = np.empty(n, dtype=np.intp)
    m = 0
    for k in range(n):
        if not (r[k] < r_limit and in_view[k]):
            continue
        a = theta + angles[k]
        x = lx + r[k] * math.cos(a)
        y = ly + r[k] * math.sin(a)
        c = _clear_cell(x, y, clearance, ox, oy, res, margin)
        if c >= 0:
            out[m] = c
            m += 1
    return out[:m].copy()


_WARM = False


def warm_up() -> float:
    """Compile (or load from the cache) every kernel here, once per process; returns the
    seconds it took."""
    global _WARM
    t0 = time.perf_counter()
    if _WARM:
        return 0.0
    path = np.array([[0.0, 0.0], [1.0, 0.0]])
    nearest_index(path, 0.2, 0.1)
    first_at_least(path, 0.2, 0.1, 0, 0.5)
    min_clearance(np.ones((2, 2), dtype=np.float32), 0.0, 0.0, 1.0, path, 0, 20)
    one = np.ones(2)
    unmapped_points(one, one, one, 0.0, 0.0, 5.0, np.ones((2, 2)), 0.0, 0.0, 1.0, 0.5)
    new_obstacle_cells(one, one, one, 0.0, 0.0, np.ones((2, 2)), 0.0, 0.0, 1.0, 0.5)
    unmapped_points_trig(one, 0.0, 0.1, 0.0, 0.0, 5.0, np.ones((2, 2)), 0.0, 0.0, 1.0, 0.5)
    new_obstacle_cells_trig(one, one, np.ones(2, dtype=np.bool_), 5.0, 0.0, 0.0, 0.0,
                            np.ones((2, 2)), 0.0, 0.0, 1.0, 0.5)
    _WARM = True
    return time.perf_counter() - t0
