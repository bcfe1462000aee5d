"""A VFH+ obstacle avoider on the robot's own laser, for shared control (FOLLOWUPS.md
section 6: a Player-style VFH+ port with the shared_control node's default parameters).

Pure obstacle avoidance: the desired direction is straight ahead. Angles are VFH angles in
degrees (90 = ahead, CCW positive); distances in the configuration are mm as in the source.

Per update (10 Hz in the source):

1. the laser's front 180 deg is resampled at 1 deg (nearest beam; ranges < 10 mm count as
   ``range_max``);
2. a 60 x 60 window of 100 mm cells around the robot: a cell is an obstacle if ``its distance +
   50 mm > the laser range in its direction`` (cells behind a return count too); its magnitude
   ``(3000 - d)^4 / 1e8`` is added to every 5-deg sector within ``+-asin((1.2 R + safety)/d)``
   of its direction; an obstacle cell closer than ``R + safety`` blocks everything;
3. binary histogram with hysteresis (> 4e6 blocked, < 2e6 free, else the previous value);
4. the minimum-turning-radius mask (radius ``v / w_max`` times the safety factor): an obstacle
   cell within ``r + R + safety`` of the left (right) turning centre blocks every direction left
   (right) of it;
5. openings (runs of free sectors in [0, 180] deg; our choice: only the front the laser sees)
   narrower than 10 deg are ignored; narrower than 80 deg give their centre, wider ones both
   borders moved 40 deg inwards and the desired direction if it lies between them;
6. the candidate minimising ``5 |d(desired)| + 1 |d(previous)|`` is picked; turn rate
   ``w = clip(round((theta - 90) / 75 * 40), +-40)`` deg/s; no candidate (blocked): +40 deg/s.

Written here because no maintained Python package implements VFH+ (the numpy histogram is a
precomputed cell x sector matrix product).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field

F64 = npt.NDArray[np.float64]


class VfhConfig(BaseModel):
    """VFH+ parameters (the shared_control node's defaults; mm, deg, deg/s)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    cell_size_mm: float = Field(100.0, gt=0.0)
    window_cells: int = Field(60, ge=4)
    sector_deg: float = Field(5.0, gt=0.0)
    robot_radius_mm: float = Field(400.0, gt=0.0)
    safety_dist_mm: float = Field(100.0, ge=0.0)
    max_speed_mm_s: float = Field(200.0, gt=0.0)
    max_turnrate_deg_s: float = Field(40.0, gt=0.0)
    min_turn_radius_safety: float = Field(1.0, ge=0.0)
    binary_high: float = Field(4e6, gt=0.0)
    binary_low: float = Field(2e6, gt=0.0)
    weight_desired: float = Field(5.0, ge=0.0)
    weight_current: float = Field(1.0, ge=0.0)
    wide_opening_deg: float = Field(80.0, gt=0.0)
    min_opening_deg: float = Field(10.0, ge=0.0)
    border_shift_deg: float = Field(40.0, ge=0.0)


def turn_rate_deg_s(theta_deg: float, max_turn: float = 40.0) -> float:
    """The source's turn-rate law for a picked direction (VFH deg): deg/s, CCW positive."""
    if 180.0 < theta_deg < 270.0:
        return max_turn
    if 270.0 < theta_deg < 360.0:
        return -max_turn
    return float(np.clip(round((theta_deg - 90.0) / 75.0 * max_turn), -max_turn, max_turn))


class Vfh:
    """The avoider; :meth:`update` gives the avoiding turn rate (rad/s)."""

    def __init__(self, config: VfhConfig | None = None) -> None:
        self.config = cfg = config or VfhConfig()
        n = cfg.window_cells
        c = (np.arange(n) - (n - 1) / 2.0) * cfg.cell_size_mm
        fx, ly = np.meshgrid(c, c, indexing="ij")  # forward x, left y (mm), robot frame
        keep = fx > 0.0
        self._x, self._y = fx[keep], ly[keep]
        self._d = np.hypot(self._x, self._y)
        self._beta = 90.0 + np.degrees(np.arctan2(self._y, self._x))  # VFH deg, 0..180
        r_enl = 1.2 * cfg.robot_radius_mm + cfg.safety_dist_mm
        self._gamma = np.degrees(np.arcsin(np.clip(r_enl / np.maximum(self._d, 1e-9), 0.0, 1.0)))
        self._mag = np.where(self._d < 3000.0, (3000.0 - self._d) ** 4 / 1e8, 0.0)
        self.n_sectors = round(360.0 / cfg.sector_deg)
        centres = (np.arange(self.n_sectors) + 0.5) * cfg.sector_deg
        diff = np.abs((centres[None, :] - self._beta[:, None] + 180.0) % 360.0 - 180.0)
        self._spread = (diff <= self._gamma[:, None]).astype(np.float64)  # cells x sectors
        self._centres = centres
        self._binary = np.zeros(self.n_sectors, dtype=bool)
        self.previous_deg = 90.0
        self.picked_deg: float | None = 90.0
        self.blocked = False

    def reset(self) -> None:
        self._binary[:] = False
        self.previous_deg, self.picked_deg, self.blocked = 90.0, 90.0, False

    def _front_ranges(self, ranges: F64, angles: F64, range_max: float) -> F64:
        want = np.radians(np.arange(-90.0, 90.5, 1.0))
        idx = np.clip(np.searchsorted(angles, want), 1, len(angles) - 1)
        left, right = angles[idx - 1], angles[idx]
        idx = np.where(np.abs(want - left) <= np.abs(right - want), idx - 1, idx)
        r = np.asarray(ranges, dtype=np.float64)[idx] * 1000.0
        outside = (want < angles[0] - 1e-6) | (want > angles[-1] + 1e-6)
        r = np.where((r < 10.0) | ~np.isfinite(r) | outside, range_max * 1000.0, r)
        return r

    def update(self, ranges: F64, angles: F64, range_max: float, v: float) -> float:
        """One update from a scan (m, laser-frame angles in rad, ascending) at speed ``v``
        (m/s); returns the avoiding turn rate (rad/s, CCW positive)."""
        cfg = self.config
        front = self._front_ranges(ranges, angles, range_max)  # index 0 = -90 deg (right)
        bearing = np.clip(np.round(self._beta - 90.0).astype(int) + 90, 0, 180)
        obstacle = self._d + 50.0 > front[bearing]
        if np.any(obstacle & (self._d < cfg.robot_radius_mm + cfg.safety_dist_mm)):
            return self._blocked()
        hist = self._spread.T @ np.where(obstacle, self._mag, 0.0)
        self._binary = np.where(hist > cfg.binary_high, True,
                                np.where(hist < cfg.binary_low, False, self._binary))
        masked = self._binary.copy()
        # Minimum turning circles (mm): centres at +-r to the left/right.
        w_max = math.radians(cfg.max_turnrate_deg_s)
        r = cfg.min_turn_radius_safety * max(abs(v), 1e-3) * 1000.0 / w_max
        reach = r + cfg.robot_radius_mm + cfg.safety_dist_mm
        obs = obstacle & (self._d < 3000.0)
        ox, oy, ob = self._x[obs], self._y[obs], self._beta[obs]
        left_block = ob[np.hypot(ox, oy - r) < reach]
        right_block = ob[np.hypot(ox, oy + r) < reach]
        phi_left = float(left_block.min()) if left_block.size else 180.0
        phi_right = float(right_block.max()) if right_block.size else 0.0
        c = self._centres
        masked |= (c > phi_left) | (c < phi_right)
        masked |= c > 180.0  # only the front the laser sees
        cands = self._candidates(masked)
        if not cands:
            return self._blocked()
        cost = [cfg.weight_desired * abs(th - 90.0) + cfg.weight_current
                * abs(th - self.previous_deg) for th in cands]
        pick = cands[int(np.argmin(cost))]
        self.previous_deg = self.picked_deg = pick
        self.blocked = False
        return math.radians(turn_rate_deg_s(pick, cfg.max_turnrate_deg_s))

    def _blocked(self) -> float:
        self.blocked, self.picked_deg = True, None
        return math.radians(self.config.max_turnrate_deg_s)

    def _candidates(self, masked: npt.NDArray[np.bool_]) -> list[float]:
        cfg = self.config
        s = cfg.sector_deg
        out: list[float] = []
        free = ~masked[: round(180.0 / s)]
        i, n = 0, len(free)
        while i < n:
            if not free[i]:
                i += 1
                continue
            j = i
            while j < n and free[j]:
                j += 1
            lo, hi = i * s, j * s  # the opening's borders (deg)
            width = hi - lo
            if width >= cfg.min_opening_deg:
                if width < cfg.wide_opening_deg:
                    out.append((lo + hi) / 2.0)
                else:
                    a, b = lo + cfg.border_shift_deg, hi - cfg.border_shift_deg
                    out += [a, b]
                    if a < 90.0 < b:
                        out.append(90.0)
            i = j
        return out


def blend(v_op: float, w_op: float, w_avoid: float, alpha: float) -> tuple[float, float]:
    """Shared control: ``v = v_op``, ``w = alpha w_op + (1 - alpha) w_avoid`` (both CCW
    positive); zero when the operator's command is exactly zero (the avoider never drives)."""
    if v_op == 0.0 and w_op == 0.0:
        return 0.0, 0.0
    return v_op, alpha * w_op + (1.0 - alpha) * w_avoid
