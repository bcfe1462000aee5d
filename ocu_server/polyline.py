"""Douglas-Peucker simplification of a polyline, compiled: the plan sent in ``path`` frames.

:func:`simplify` returns exactly what ``skimage.measure.approximate_polygon(coords, tolerance)``
(scikit-image 0.26) returns, point for point and bit for bit: the same recursion (a stack of
(start, end) segments), the same distance per interior point (perpendicular distance
``|x cos a + y sin a - d|`` with ``a = -arctan2(dx, dy)`` when the point projects inside the
segment, else the distance to the nearer end), the same operation order, and the same choice
of the split point (the first maximum, NaN counted as the maximum like ``np.argmax``). Float64
``sin`` / ``cos`` / ``arctan2`` are libm's in numba, which is what numpy computes on this
platform (0 differences in 2e5 arguments, measured; ``tests/test_server_encode.py`` compares
both on real plans and random chains).

Why: scikit-image runs one batch of numpy calls per segment in Python: 9-14 ms of CPU for one
of sim_maze's plans (~900 points, mean; the 1,313-point plan to waypoint B: 29 ms against
0.16 ms compiled, on a loaded machine). A live session re-encodes its plan ~2x a second, so a
worker's event loop stalled for 10-20 ms at a time and the other sessions' ticks waited behind
it (benchmarks/README.md, "The worker's time outside Trial.step").

Units are the caller's (map-frame metres, ``tolerance`` in m). Used by the live session's
``path`` frames and by the recorder's stored plans (``experiment/scans.encode_plan``, which
called scikit-image before: the same output).

Example::

    >>> import numpy as np
    >>> simplify(np.array([[0.0, 0.0], [1.0, 0.001], [2.0, 0.0]]), 0.01).tolist()
    [[0.0, 0.0], [2.0, 0.0]]
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@numba.njit(cache=True, nogil=True)
def _keep(coords: F64Array, tolerance: float) -> BoolArray:  # pragma: no cover - compiled
    """The points Douglas-Peucker keeps (skimage's loop, scalar by scalar)."""
    n = coords.shape[0]
    chain = np.zeros(n, dtype=np.bool_)
    dists = np.zeros(n)
    chain[0] = True
    chain[n - 1] = True
    stack_s = np.empty(n + 1, dtype=np.int64)
    stack_e = np.empty(n + 1, dtype=np.int64)
    top = 0
    stack_s[0], stack_e[0] = 0, n - 1
    top = 1
    while top > 0:
        top -= 1
        start, end = stack_s[top], stack_e[top]
        r0, c0 = coords[start, 0], coords[start, 1]
        r1, c1 = coords[end, 0], coords[end, 1]
        dr = r1 - r0
        dc = c1 - c0
        angle = -math.atan2(dr, dc)
        sin_a, cos_a = math.sin(angle), math.cos(angle)
        seg_dist = c0 * sin_a + r0 * cos_a
        best = -1
        any_over = False
        for i in range(start + 1, end):
            r, c = coords[i, 0], coords[i, 1]
            dr0 = r - r0
            dc0 = c - c0
            dr1 = r - r1
            dc1 = c - c1
            pl0 = dr0 * dr + dc0 * dc
            pl1 = -dr1 * dr - dc1 * dc
            if pl0 > 0 and pl1 > 0:
                d = abs(r * cos_a + c * sin_a - seg_dist)
            else:
                d = min(math.sqrt(dc0 * dc0 + dr0 * dr0), math.sqrt(dc1 * dc1 + dr1 * dr1))
            dists[i] = d
            if d > tolerance:
                any_over = True
            # np.argmax: the first maximum; the first NaN wins over any number
            if best < 0:
                best = i
            else:
                b = dists[best]
                if not math.isnan(b) and (math.isnan(d) or d > b):
                    best = i
        if any_over:
            new_end = best
            stack_s[top], stack_e[top] = new_end, end
            top += 1
            stack_s[top], stack_e[top] = start, new_end
            top += 1
            chain[new_end] = True
    return chain


def simplify(coords: F64Array, tolerance: float) -> F64Array:
    """The simplified chain (L, 2) of ``coords`` (K, 2), L <= K; ``coords`` itself when
    ``tolerance <= 0``, as scikit-image."""
    if tolerance <= 0:
        return coords
    pts = np.ascontiguousarray(coords, dtype=np.float64)
    if pts.shape[0] < 2:
        return pts[np.ones(pts.shape[0], dtype=np.bool_)]
    return pts[_keep(pts, float(tolerance))]


def warm_up() -> None:
    """Compile (or load from numba's cache) the kernel: ~ms from the cache, ~1 s cold."""
    simplify(np.zeros((3, 2)), 0.01)
