"""Whether compiled code may compute numpy's float64 ``sin`` / ``cos`` / ``arctan2`` itself.

numba lowers ``math.sin`` / ``math.cos`` / ``math.atan2`` to the C library's functions (glibc's
libm here; a ``sin`` and a ``cos`` of the same argument become one ``sincos`` call, which
returns the same two values). numpy's float64 ufuncs call the same libm functions on a CPU
without AVX-512 (this project's machines: 0 differences in 12e6 arguments, measured), but use
their own SIMD code (SVML, rounded differently) on AVX-512 CPUs. The kernels that compute these
functions themselves (the laser's and the particle filter's) are therefore used only when
:func:`compiled_trig_is_numpy` holds, i.e. when the compiled functions give numpy's bits on a
sample of arguments spanning the angles and coordinates these kernels see; otherwise the
callers keep the numpy trigonometry (the same results as before, on any platform).
"""

from __future__ import annotations

import functools
import math

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]


@numba.njit(cache=True, nogil=True)
def _trig(x: F64Array, y: F64Array, s: F64Array, c: F64Array,
          a: F64Array) -> None:  # pragma: no cover - compiled
    """``s = sin x``, ``c = cos x`` (as the kernels compute them: both of one argument in one
    loop body) and ``a = atan2(y, x)``."""
    for i in range(x.shape[0]):
        v = x[i]
        s[i] = math.sin(v)
        c[i] = math.cos(v)
        a[i] = math.atan2(y[i], v)


def sample() -> tuple[F64Array, F64Array]:
    """The check's arguments (x, y): angles up to +-4 pi (beam and particle angles reach
    ~+-5.5 rad), coordinates up to +-60 m at several scales, zeros, signed zeros, +-pi and the
    beam-grid angles."""
    rng = np.random.default_rng(20261222)
    parts = [rng.uniform(-4.0 * math.pi, 4.0 * math.pi, 60_000),
             rng.uniform(-60.0, 60.0, 20_000),
             rng.normal(0.0, 1.0, 20_000) * rng.choice([1e-9, 1e-4, 1e-2, 1.0], 20_000),
             np.array([0.0, -0.0, math.pi, -math.pi, math.pi / 2, -math.pi / 2, 1e-300]),
             math.radians(-135.0) + math.radians(0.25) * np.arange(1081, dtype=np.float64)]
    x = np.concatenate(parts)
    y = rng.permutation(x)
    return x, y


def compiled_values(x: F64Array, y: F64Array) -> tuple[F64Array, F64Array, F64Array]:
    """(sin x, cos x, atan2(y, x)) as the compiled kernels compute them."""
    s, c, a = np.empty_like(x), np.empty_like(x), np.empty_like(x)
    _trig(x, y, s, c, a)
    return s, c, a


@functools.cache
def compiled_trig_is_numpy() -> bool:
    """True when compiled ``sin`` / ``cos`` / ``atan2`` equal numpy's float64 ufuncs bit for bit
    on :func:`sample` (checked once per process, ~10 ms)."""
    x, y = sample()
    s, c, a = compiled_values(x, y)
    return bool(s.tobytes() == np.sin(x).tobytes() and c.tobytes() == np.cos(x).tobytes()
                and a.tobytes() == np.arctan2(y, x).tobytes())
