"""Compiled (numba) inner loops of the simulated laser: culling, the (face, beam) z-buffer.

Same rules as :mod:`ocu_server.nav.kernels`: IEEE-exact float arithmetic (+, -, *, /, ceil,
floor, comparisons), no ``fastmath``; the result is bit-identical to the numpy code it replaces
(``Laser.scan_numpy``, tested against it). :func:`scan` also computes the face end points'
``atan2`` and the beams' ``cos`` / ``sin`` (libm, the beams' only where a face needs them);
it is used only where those equal numpy's (:func:`ocu_server.sim.libm.compiled_trig_is_numpy`),
elsewhere :func:`cull` + numpy trigonometry + :func:`intervals_zbuffer`. Cached on disk
(``cache=True``).
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.intp]

_TWO_PI = 2.0 * math.pi


@numba.njit(cache=True, nogil=True, inline="always")
def _beam_span(a: float, b: float, shift: int, amin: float, inc: float, n: int
               ) -> tuple[int, int]:  # pragma: no cover - compiled
    """The beams k0 .. k1 (inclusive) whose angles ``amin + k inc`` lie in [a, b] shifted by
    0, +2 pi or -2 pi (``shift`` 0, 1, 2), clipped to 0 .. n - 1."""
    if shift == 1:
        a, b = a + _TWO_PI, b + _TWO_PI
    elif shift == 2:
        a, b = a - _TWO_PI, b - _TWO_PI
    k0 = int(max(math.ceil((a - amin) / inc), 0.0))
    k1 = int(min(math.floor((b - amin) / inc), n - 1))
    return k0, k1


@numba.njit(cache=True, nogil=True, inline="always")
def _interval(a0: float, a1: float, eps: float) -> tuple[float, float]:  # pragma: no cover
    """A face's beam-angle interval (lo, hi) from its end-point angles (laser frame, rad):
    ``a0`` wrapped to [-pi, pi), the signed span wrapped likewise, widened by ``eps``
    (Python / numpy float ``%``)."""
    pi = math.pi
    b0 = (a0 + pi) % _TWO_PI - pi
    span = (a1 - b0 + pi) % _TWO_PI - pi
    return b0 + min(span, 0.0) - eps, b0 + max(span, 0.0) + eps


@numba.njit(cache=True, nogil=True, inline="always")
def _faces_towards(lx: float, ly: float, range_max: float, vertical: BoolArray,
                   coord: F64Array, normal: F64Array
                   ) -> tuple[F64Array, IntArray]:  # pragma: no cover - compiled
    """(gap per face = its line's coordinate minus the laser's, indices of the faces turned
    towards the laser at (lx, ly) and nearer than ``range_max`` across their line)."""
    nf = coord.shape[0]
    gap = np.empty(nf)
    sel = np.empty(nf, dtype=np.intp)
    ns = 0
    for f in range(nf):
        g = coord[f] - (lx if vertical[f] else ly)
        gap[f] = g
        if g * normal[f] < 0.0 and abs(g) < range_max:
            sel[ns] = f
            ns += 1
    return gap, sel[:ns]


@numba.njit(cache=True, nogil=True, inline="always")
def _clip(out: F64Array, range_min: float, range_max: float) -> None:  # pragma: no cover
    """Clip the ranges to [range_min, range_max] in place (NaN stays NaN)."""
    for k in range(out.shape[0]):
        v = out[k]
        if v < range_min:
            out[k] = range_min
        elif v > range_max:
            out[k] = range_max


@numba.njit(cache=True, nogil=True)
def zbuffer(out: F64Array, sel: IntArray, lo: F64Array, hi: F64Array, vertical: BoolArray,
            gap: F64Array, cos_b: F64Array, sin_b: F64Array, amin: float, inc: float
            ) -> None:  # pragma: no cover - compiled
    """For each kept face ``sel[q]`` with beam-angle interval ``[lo[q], hi[q]]`` (laser frame,
    rad; also tested shifted by +-2 pi), every beam ``k`` in it gets ``out[k] = min(out[k],
    gap[f] / dir_k)`` with ``dir_k = cos_b[k]`` for a vertical face, else ``sin_b[k]`` (the
    distance along the beam to the face's line), as ``np.minimum.at`` does (NaN wins)."""
    n = out.shape[0]
    for shift in range(3):
        for q in range(sel.shape[0]):
            k0, k1 = _beam_span(lo[q], hi[q], shift, amin, inc, n)
            f = sel[q]
            g = gap[f]
            vert = vertical[f]
            for k in range(k0, k1 + 1):
                d = g / (cos_b[k] if vert else sin_b[k])
                o = out[k]
                if o == o and (d != d or d < o):
                    out[k] = d


@numba.njit(cache=True, nogil=True)
def cull(lx: float, ly: float, range_max: float, vertical: BoolArray, coord: F64Array,
         normal: F64Array, ax: F64Array, ay: F64Array, bx: F64Array, by: F64Array
         ) -> tuple[F64Array, IntArray, F64Array, F64Array, F64Array, F64Array]:  # pragma: no cover
    """Faces turned towards the laser at (lx, ly) and nearer than ``range_max`` across their
    line: (gap per face = its line's coordinate minus the laser's, indices of the kept faces,
    and their end points relative to the laser: a_y, a_x, b_y, b_x)."""
    gap, sel = _faces_towards(lx, ly, range_max, vertical, coord, normal)
    ns = sel.shape[0]
    day, dax, dby, dbx = np.empty(ns), np.empty(ns), np.empty(ns), np.empty(ns)
    for q in range(ns):
        f = sel[q]
        day[q] = ay[f] - ly
        dax[q] = ax[f] - lx
        dby[q] = by[f] - ly
        dbx[q] = bx[f] - lx
    return gap, sel, day, dax, dby, dbx


@numba.njit(cache=True, nogil=True)
def intervals_zbuffer(out: F64Array, sel: IntArray, a0: F64Array, a1: F64Array, eps: float,
                      vertical: BoolArray, gap: F64Array, cos_b: F64Array, sin_b: F64Array,
                      amin: float, inc: float, range_min: float, range_max: float
                      ) -> None:  # pragma: no cover - compiled
    """Each kept face's beam-angle interval from its end-point angles ``a0``, ``a1`` (laser
    frame, rad: ``a0`` wrapped to [-pi, pi), the signed span wrapped likewise, widened by
    ``eps``; Python / numpy float ``%``), then :func:`zbuffer`, then the clip to
    [range_min, range_max]."""
    ns = sel.shape[0]
    lo = np.empty(ns)
    hi = np.empty(ns)
    for q in range(ns):
        lo[q], hi[q] = _interval(a0[q], a1[q], eps)
    zbuffer(out, sel, lo, hi, vertical, gap, cos_b, sin_b, amin, inc)
    _clip(out, range_min, range_max)


@numba.njit(cache=True, nogil=True)
def scan(lx: float, ly: float, th: float, occ: npt.NDArray[np.int8], origin_x: float,
         origin_y: float, res: float, vertical: BoolArray, coord: F64Array, normal: F64Array,
         ax: F64Array, ay: F64Array, bx: F64Array, by: F64Array, angles: F64Array, eps: float,
         amin: float, inc: float, range_min: float, range_max: float
         ) -> F64Array:  # pragma: no cover - compiled
    """Ranges (m) of all beams (laser-frame ``angles``) from the laser origin (lx, ly) at
    heading ``th`` (world frame): ``range_min`` everywhere if the origin's cell of ``occ``
    (placement origin_x, origin_y, res) is occupied (100), else :func:`cull`, the end-point
    angles ``atan2(a - l) - th``, :func:`intervals_zbuffer` with ``cos`` / ``sin`` of
    ``th + angles[k]`` computed when a face first needs beam ``k``."""
    n = angles.shape[0]
    fx = np.floor((lx - origin_x) / res)
    fy = np.floor((ly - origin_y) / res)
    if 0.0 <= fx < occ.shape[1] and 0.0 <= fy < occ.shape[0] and occ[int(fy), int(fx)] == 100:
        out = np.empty(n)
        out[:] = range_min
        return out
    out = np.empty(n)
    out[:] = np.inf
    gap, sel = _faces_towards(lx, ly, range_max, vertical, coord, normal)
    ns = sel.shape[0]
    lo = np.empty(ns)
    hi = np.empty(ns)
    for q in range(ns):
        f = sel[q]
        lo[q], hi[q] = _interval(math.atan2(ay[f] - ly, ax[f] - lx) - th,
                                 math.atan2(by[f] - ly, bx[f] - lx) - th, eps)
    cos_b = np.empty(n)
    sin_b = np.empty(n)
    done = np.zeros(n, dtype=np.bool_)
    for shift in range(3):
        for q in range(ns):
            k0, k1 = _beam_span(lo[q], hi[q], shift, amin, inc, n)
            f = sel[q]
            g = gap[f]
            vert = vertical[f]
            for k in range(k0, k1 + 1):
                if not done[k]:
                    ang = th + angles[k]
                    cos_b[k] = math.cos(ang)
                    sin_b[k] = math.sin(ang)
                    done[k] = True
                d = g / (cos_b[k] if vert else sin_b[k])
                o = out[k]
                if o == o and (d != d or d < o):
                    out[k] = d
    _clip(out, range_min, range_max)
    return out


def warm_up() -> float:
    """Compile (or load from the cache) the kernels and run the compiled-trigonometry check
    (:func:`ocu_server.sim.libm.compiled_trig_is_numpy`); returns the seconds it took."""
    from ocu_server.sim import libm

    t0 = time.perf_counter()
    libm.compiled_trig_is_numpy()
    z = np.zeros(1)
    v = np.zeros(1, dtype=np.bool_)
    zbuffer(np.full(2, np.inf), np.zeros(1, dtype=np.intp), z, z, v, z + 1.0, np.ones(2),
            np.ones(2), 0.0, 1.0)
    gap, sel, _, _, _, _ = cull(0.0, 0.0, 1.0, v, z + 0.5, z - 1.0, z, z, z, z)
    intervals_zbuffer(np.full(2, np.inf), sel, z, z, 0.0, v, gap, np.ones(2), np.ones(2), 0.0,
                      1.0, 0.0, 1.0)
    scan(0.5, 0.5, 0.0, np.zeros((1, 1), dtype=np.int8), 0.0, 0.0, 1.0, v, z + 0.5, z - 1.0, z,
         z, z, z, z, 0.0, 0.0, 1.0, 0.0, 1.0)
    return time.perf_counter() - t0
