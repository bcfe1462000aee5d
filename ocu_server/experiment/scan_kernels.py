"""Compiled packing of the recorder's scans (:func:`ocu_server.experiment.scans.encode_ranges`).

Integer and IEEE-exact work only (``rint`` of ``r * 100``, comparisons): the same codes as the
numpy form (``scans._encode_ranges_numpy``, tested against it) for every input, inf / NaN
included. Cached on disk (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

F64Array = npt.NDArray[np.float64]
U16Array = npt.NDArray[np.uint16]


@numba.njit(cache=True, nogil=True)
def encode_cm(out: U16Array, r: F64Array, step: int, range_max: float, max_cm: float,
              no_return: int) -> None:  # pragma: no cover - compiled
    """``out[i]`` = beam ``i * step`` of ``r`` (m) in cm, rounded half to even and clipped to
    [0, max_cm]; ``no_return`` for a non-finite range or one >= ``range_max``."""
    for i in range(out.shape[0]):
        v = r[i * step]
        if not np.isfinite(v) or v >= range_max:
            out[i] = no_return
        else:
            x = np.rint(v * 100.0)
            if x < 0.0:
                x = 0.0
            elif x > max_cm:
                x = max_cm
            out[i] = int(x)
