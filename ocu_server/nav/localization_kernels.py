"""Compiled (numba) inner loop of the particle filter's likelihood-field sensor model.

Same rules as :mod:`ocu_server.nav.kernels`: only IEEE-exact float arithmetic (+, -, *, /,
floor, comparisons), no transcendental function (the particles' ``cos`` / ``sin`` stay in
numpy, whose SIMD versions round differently from LLVM's libm), no ``fastmath``. The per-
particle sum over beams reproduces numpy's pairwise summation of a short contiguous row (8
interleaved partial sums, combined ``((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))``, then
the remainder in order; fewer than 8 terms: in order), so the weights are bit-identical to the
numpy reference ``ParticleFilter._likelihood_numpy`` (tested against it). Cached on disk.

:func:`likelihood_trig` and :func:`motion` also compute the particles' ``cos`` / ``sin``
(libm; a ``sin`` and a ``cos`` of one argument are one ``sincos`` call): the particle filter
uses them only where those equal numpy's (:func:`ocu_server.sim.libm.compiled_trig_is_numpy`),
elsewhere :func:`likelihood` with numpy trigonometry.
"""

from __future__ import annotations

import math
import time

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True, inline="always")
def _pairwise_row(v: F64Array) -> float:  # pragma: no cover - compiled
    """numpy's ``pairwise_sum`` for n <= 128 terms (no blocking below 128)."""
    n = v.shape[0]
    if n < 8:
        res = 0.0
        for i in range(n):
            res += v[i]
        return res
    r0, r1, r2, r3 = v[0], v[1], v[2], v[3]
    r4, r5, r6, r7 = v[4], v[5], v[6], v[7]
    i = 8
    while i < n - (n % 8):
        r0 += v[i]
        r1 += v[i + 1]
        r2 += v[i + 2]
        r3 += v[i + 3]
        r4 += v[i + 4]
        r5 += v[i + 5]
        r6 += v[i + 6]
        r7 += v[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += v[i]
        i += 1
    return float(res)


@numba.njit(cache=True, nogil=True, inline="always")
def _pz_cubed(ex: float, ey: float, pz: F64Array, origin_x: float, origin_y: float,
              inv: float, pad_w: int, pad_h: int) -> float:  # pragma: no cover - compiled
    """``pz^3`` at the beam end point (ex, ey) (m, map frame) in the padded likelihood grid
    (flat, ``pad_w`` wide, one cell of padding; indices clipped to the border)."""
    fx = np.floor((ex - origin_x) * inv) + 1.0
    fy = np.floor((ey - origin_y) * inv) + 1.0
    fx = min(max(fx, 0.0), pad_w - 1.0)
    fy = min(max(fy, 0.0), pad_h - 1.0)
    v = float(pz[int(fy) * pad_w + int(fx)])
    return v * v * v


@numba.njit(cache=True, nogil=True)
def likelihood(ox: F64Array, oy: F64Array, r: F64Array, cos_a: F64Array, sin_a: F64Array,
               pz: F64Array, origin_x: float, origin_y: float, inv: float, pad_w: int,
               pad_h: int) -> F64Array:  # pragma: no cover - compiled
    """``1 + sum_beams pz^3`` per particle: beam end points ``o + r cos/sin(a)`` looked up in
    the padded likelihood grid ``pz`` (flat, ``pad_w`` wide; indices clipped to the border)."""
    n, nb = cos_a.shape
    out = np.empty(n)
    terms = np.empty(nb)
    if nb > 128:  # numpy's pairwise blocks: not reproduced here, never used (max_beams 30)
        raise ValueError("at most 128 beams")
    for p in range(n):
        for b in range(nb):
            terms[b] = _pz_cubed(ox[p] + r[b] * cos_a[p, b], oy[p] + r[b] * sin_a[p, b], pz,
                                 origin_x, origin_y, inv, pad_w, pad_h)
        out[p] = 1.0 + _pairwise_row(terms)
    return out


@numba.njit(cache=True, nogil=True)
def likelihood_trig(p: F64Array, r: F64Array, ang: F64Array, mount_x: float, mount_y: float,
                    pz: F64Array, origin_x: float, origin_y: float, inv: float, pad_w: int,
                    pad_h: int) -> F64Array:  # pragma: no cover - compiled
    """:func:`likelihood` with the laser origins and beam directions computed here from the
    (N, 3) particles ``p`` (x, y, theta; map frame): origin ``(x + c mx - s my, y + s mx +
    c my)`` with ``c, s = cos, sin theta``, beam ``b`` at angle ``theta + ang[b]``."""
    n = p.shape[0]
    nb = ang.shape[0]
    out = np.empty(n)
    terms = np.empty(nb)
    if nb > 128:  # numpy's pairwise blocks: not reproduced here, never used (max_beams 30)
        raise ValueError("at most 128 beams")
    for i in range(n):
        th = p[i, 2]
        ct = math.cos(th)
        st = math.sin(th)
        ox = p[i, 0] + ct * mount_x - st * mount_y
        oy = p[i, 1] + st * mount_x + ct * mount_y
        for b in range(nb):
            a = th + ang[b]
            ca = math.cos(a)
            sa = math.sin(a)
            terms[b] = _pz_cubed(ox + r[b] * ca, oy + r[b] * sa, pz, origin_x, origin_y, inv,
                                 pad_w, pad_h)
        out[i] = 1.0 + _pairwise_row(terms)
    return out


@numba.njit(cache=True, nogil=True)
def motion(p: F64Array, z: F64Array, rot1: float, s_r1: float, trans: float, s_t: float,
           rot2: float, s_r2: float) -> None:  # pragma: no cover - compiled
    """In place on the (N, 3) particles: the odometry motion (rot1, trans, rot2) perturbed by
    ``-s * z`` (standard normals ``z``, (N, 3)), heading wrapped to [-pi, pi) with numpy's
    float ``%`` (``ParticleFilter._motion_numpy``)."""
    pi = math.pi
    two_pi = 2.0 * math.pi
    for i in range(p.shape[0]):
        r1 = rot1 - s_r1 * z[i, 0]
        tr = trans - s_t * z[i, 1]
        r2 = rot2 - s_r2 * z[i, 2]
        th = p[i, 2] + r1
        p[i, 0] += tr * math.cos(th)
        p[i, 1] += tr * math.sin(th)
        p[i, 2] = ((th + r2) - 0.0 + pi) % two_pi - pi


def warm_up() -> float:
    """Compile (or load from the cache) the kernel; returns the seconds it took."""
    t0 = time.perf_counter()
    z = np.zeros(1)
    likelihood(z, z, z, np.zeros((1, 1)), np.zeros((1, 1)), np.ones(9), 0.0, 0.0, 1.0, 3, 3)
    likelihood_trig(np.zeros((1, 3)), z, z, 0.0, 0.0, np.ones(9), 0.0, 0.0, 1.0, 3, 3)
    motion(np.zeros((1, 3)), np.zeros((1, 3)), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return time.perf_counter() - t0
