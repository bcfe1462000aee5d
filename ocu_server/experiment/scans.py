"""What the recorder keeps of the robot's laser and plan, and how it packs them.

Scans: the robot's own (noisy) scans, decimated in angle (every ``scan_beam_step``-th beam,
first beam kept) and optionally in time (``scan_rate_hz``, default every scan at the laser rate),
as little-endian ``uint16`` centimetres: 0..65534 cm; :data:`NO_RETURN` (65535) is a beam without
a return, which decodes to ``+inf`` (REP-117). 271 beams at 10 Hz is 5.4 kB/s of blob, about
0.33 MB per trial-minute (``benchmarks/bench_scan_store.py`` measures the database growth).

Plans: the global plan the OCU shows (``TrialState.path``), simplified (Douglas-Peucker,
``plan_tolerance_m``, via scikit-image) and stored as float32 ``(x, y)`` pairs (m, world frame)
when it changes, at most every ``plan_min_interval_s``.

Both are on by default and are turned off per study (``recording: {scans: false}``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.experiment import scan_kernels

__all__ = ["NO_RETURN", "RecordingConfig", "ScanRecord", "decode_plan", "decode_ranges",
           "encode_plan", "encode_ranges"]

NO_RETURN = 0xFFFF
"""The uint16 code of a beam without a return (decodes to +inf)."""
_MAX_CM = NO_RETURN - 1


class RecordingConfig(BaseModel):
    """What a study records besides samples and events (the ``recording`` block of a study)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    scans: bool = Field(default=True, description="record the robot's laser scans")
    scan_beam_step: int = Field(default=4, ge=1, le=1000,
                                description="keep every n-th beam (1 = all; 4: 1081 -> 271)")
    scan_rate_hz: float | None = Field(
        default=None, gt=0.0, le=1000.0,
        description="record scans at most this often (Hz); None = every scan (laser rate)")
    plans: bool = Field(default=True, description="record the global plan when it changes")
    plan_min_interval_s: float = Field(default=1.0, ge=0.0, le=3600.0,
                                       description="at most one plan per this many sim seconds")
    plan_tolerance_m: float = Field(default=0.01, ge=0.0, le=1.0,
                                    description="Douglas-Peucker tolerance of stored plans (m)")


def encode_ranges(ranges: npt.ArrayLike, range_max: float, step: int = 1) -> bytes:
    """Every ``step``-th range (m) as uint16 cm; ``>= range_max``, inf and NaN are no return.
    Compiled (:func:`scan_kernels.encode_cm`), the bytes of :func:`_encode_ranges_numpy`."""
    r = np.ascontiguousarray(ranges, dtype=np.float64)
    if step < 1 or r.ndim != 1:
        return _encode_ranges_numpy(r, range_max, step)
    out = np.empty((r.shape[0] + step - 1) // step, dtype="<u2")
    scan_kernels.encode_cm(out, r, step, float(range_max), float(_MAX_CM), NO_RETURN)
    return out.tobytes()


def _encode_ranges_numpy(ranges: npt.ArrayLike, range_max: float, step: int = 1) -> bytes:
    """The numpy form of :func:`encode_ranges`."""
    r = np.asarray(ranges, dtype=np.float64)[::step]
    no_return = ~np.isfinite(r) | (r >= range_max)
    cm = np.clip(np.rint(np.where(no_return, 0.0, r) * 100.0), 0, _MAX_CM).astype("<u2")
    cm[no_return] = NO_RETURN
    return cm.tobytes()


def decode_ranges(blob: bytes) -> npt.NDArray[np.float64]:
    """Ranges (m) from :func:`encode_ranges`; no return = +inf."""
    cm = np.frombuffer(blob, dtype="<u2")
    out = cm.astype(np.float64) / 100.0
    out[cm == NO_RETURN] = math.inf
    return out


def encode_plan(path: npt.ArrayLike, tolerance: float = 0.0) -> bytes:
    """A path (N x 2+, m) as float32 little-endian (x, y) pairs, simplified to within
    ``tolerance`` (m; end points kept) when it is > 0."""
    p = np.asarray(path, dtype=np.float64)
    if p.size == 0:
        return b""
    p = p.reshape(len(p), -1)[:, :2]
    if tolerance > 0.0 and len(p) > 2:
        from ocu_server.polyline import simplify  # exactly skimage's approximate_polygon

        p = simplify(np.ascontiguousarray(p), tolerance)
    return np.ascontiguousarray(p, dtype="<f4").tobytes()


def decode_plan(blob: bytes) -> npt.NDArray[np.float64]:
    """(N, 2) float64 from :func:`encode_plan`."""
    return np.frombuffer(blob, dtype="<f4").astype(np.float64).reshape(-1, 2)


@dataclass(frozen=True)
class ScanRecord:
    """One recorded scan: sim time ``t`` (s), the laser's world pose (m, rad) at the scan, and
    its beams: ``ranges`` (m, +inf = no return) at ``angle_min + i * angle_increment`` (rad,
    laser frame; the increment of the kept beams)."""

    tick: int
    t: float
    laser_x: float
    laser_y: float
    laser_theta: float
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: npt.NDArray[np.float64]

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}
