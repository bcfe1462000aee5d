"""Pioneer 3-DX motion limits and footprint (robot base frame: x forward, y left, metres)."""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ocu_server.geometry import Twist2D

_Corners = tuple[tuple[float, float], ...]

_P3DX_FOOTPRINT: _Corners = (
    (0.22, 0.21),
    (0.22, -0.21),
    (-0.23, -0.21),
    (-0.23, 0.21),
)


class RobotLimits(BaseModel):
    """Velocity / acceleration limits (m/s, rad/s, m/s^2, rad/s^2) and footprint polygon (m).

    ``acc_v`` applies while |v| grows, ``dec_v`` while |v| shrinks (braking); ``acc_w`` applies to
    the angular velocity in both directions.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_v: float = Field(0.4, gt=0.0, le=5.0)
    max_reverse_v: float = Field(0.4, ge=0.0, le=5.0)
    max_w: float = Field(0.8, gt=0.0, le=10.0)
    acc_v: float = Field(0.5, gt=0.0, le=50.0)
    dec_v: float = Field(1.0, gt=0.0, le=50.0)
    acc_w: float = Field(2.0, gt=0.0, le=100.0)
    footprint: tuple[tuple[float, float], ...] = _P3DX_FOOTPRINT

    @field_validator("footprint")
    @classmethod
    def _check_footprint(cls, v: _Corners) -> _Corners:
        if len(v) < 3:
            raise ValueError("footprint needs at least 3 corners")
        if not all(math.isfinite(a) and math.isfinite(b) for a, b in v):
            raise ValueError("footprint corners must be finite")
        return v

    def footprint_array(self) -> npt.NDArray[np.float64]:
        """Footprint corners as an (N, 2) array in the base frame (m)."""
        return np.asarray(self.footprint, dtype=np.float64)

    @property
    def footprint_radius(self) -> float:
        """Circumscribed radius (m) of the footprint about the base centre."""
        return float(np.max(np.hypot(*self.footprint_array().T)))

    def clamp(self, cmd: Twist2D) -> tuple[Twist2D, bool]:
        """Clamp a command to the velocity limits; returns (clamped command, whether it changed).

        Non-finite components are replaced by 0 (and reported as clamped).
        """
        v = cmd.v if math.isfinite(cmd.v) else 0.0
        w = cmd.w if math.isfinite(cmd.w) else 0.0
        v = min(max(v, -self.max_reverse_v), self.max_v)
        w = min(max(w, -self.max_w), self.max_w)
        return Twist2D(v, w), (v != cmd.v or w != cmd.w)
