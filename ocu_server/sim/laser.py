"""Simulated 2D laser scanner (Hokuyo-like) ray-cast against an occupancy grid.

Frames: the laser frame is the robot base frame shifted by (mount_x, mount_y) (m), same
heading; beam angles (rad) follow ROS ``sensor_msgs/LaserScan``: ``angle_min = -fov/2``,
``angle_increment = resolution``, counter-clockwise. Ranges (m) are from the laser origin to
the first boundary of an occupied cell (value 100); unknown (-1) and free cells are
transparent, and outside the grid is empty space (no return, ``range_max``).

Algorithm (hand-written: no library ray-casts a grid vectorised over beams). The boundary
between occupied and non-occupied cells is precomputed once as axis-aligned *faces*, with
collinear neighbouring cell edges merged into maximal segments, each knowing the side it
faces. A scan is then a vectorised "polar z-buffer": cull faces turned away from the laser
or beyond range_max, convert each remaining face to its interval of beam indices (exact,
from its end-point angles), expand (face, beam) pairs with ``np.repeat``, intersect each
beam with its face's line in closed form and keep the nearest hit per beam
(``np.minimum.at``). Hits are exact cell-boundary distances (floating-point accuracy), so a
ray clipping just the corner of a cell is seen too. Cost grows with the number of faces and
the depth complexity, not with the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D
from ocu_server.sim import laser_kernels, libm

FloatArray = npt.NDArray[np.float64]

_ANGLE_EPS = 1e-9  # rad; widens face intervals so beams through a shared corner are kept


class LaserConfig(BaseModel):
    """Laser geometry: field of view / resolution (deg), ranges (m), rate (Hz), mount (m)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    fov_deg: float = Field(270.0, gt=0.0, le=360.0)
    resolution_deg: float = Field(0.25, gt=0.0, le=90.0)
    range_min: float = Field(0.02, ge=0.0)
    range_max: float = Field(30.0, gt=0.0, le=1000.0)
    rate_hz: float = Field(10.0, gt=0.0, le=1000.0)
    mount_x: float = Field(-0.15, ge=-5.0, le=5.0)
    mount_y: float = Field(0.0, ge=-5.0, le=5.0)

    @model_validator(mode="after")
    def _check(self) -> LaserConfig:
        if self.range_min >= self.range_max:
            raise ValueError("range_min must be < range_max")
        return self

    @property
    def angle_min(self) -> float:
        """First beam angle (rad, laser frame)."""
        return -math.radians(self.fov_deg) / 2.0

    @property
    def angle_increment(self) -> float:
        """Angle between beams (rad)."""
        return math.radians(self.resolution_deg)

    @property
    def num_beams(self) -> int:
        """round(fov / resolution) + 1 (1081 for the defaults)."""
        return round(self.fov_deg / self.resolution_deg) + 1

    def angles(self) -> FloatArray:
        """Beam angles (rad) in the laser frame."""
        return self.angle_min + self.angle_increment * np.arange(self.num_beams, dtype=np.float64)

    def origin(self, pose: Pose2D) -> tuple[float, float]:
        """World position (m) of the laser origin for a robot base pose."""
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        return (pose.x + c * self.mount_x - s * self.mount_y,
                pose.y + s * self.mount_x + c * self.mount_y)


@dataclass(frozen=True, slots=True)
class LaserScan:
    """One scan (ROS LaserScan subset): time (s), angles (rad), ranges (m)."""

    t: float
    angle_min: float
    angle_increment: float
    ranges: FloatArray
    range_min: float
    range_max: float

    def quantised(self, step: float = 0.01) -> npt.NDArray[np.uint16]:
        """Ranges rounded to multiples of ``step`` (m) as uint16 (saturating) for streaming."""
        return quantise_ranges(self.ranges, step)


def quantise_ranges(ranges: FloatArray, step: float = 0.01) -> npt.NDArray[np.uint16]:
    """Ranges (m) as uint16 counts of ``step`` m, rounded and saturated to [0, 65535]."""
    if not step > 0.0:
        raise ValueError("step must be > 0 m")
    q = np.rint(np.nan_to_num(np.asarray(ranges, dtype=np.float64), nan=0.0) / step)
    return np.clip(q, 0, 65535).astype(np.uint16)


@dataclass(frozen=True, slots=True)
class GridFaces:
    """Boundary faces of the occupied cells, as merged axis-aligned segments (world m).

    Face i lies on the line ``x = coord[i]`` (``vertical[i]``) or ``y = coord[i]``, spanning
    ``[lo[i], hi[i]]`` along the other axis; it is visible from the side ``sign(normal[i])``
    (+1: from larger x or y).
    """

    vertical: npt.NDArray[np.bool_]
    coord: FloatArray
    lo: FloatArray
    hi: FloatArray
    normal: FloatArray

    @property
    def count(self) -> int:
        return int(self.coord.shape[0])


def _runs(mask: npt.NDArray[np.bool_]) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp],
                                                npt.NDArray[np.intp]]:
    """Maximal runs of True along axis 1 of a 2D mask: (row, start, stop_exclusive)."""
    pad = np.zeros((mask.shape[0], mask.shape[1] + 2), dtype=np.int8)
    pad[:, 1:-1] = mask
    d = np.diff(pad, axis=1)
    rs, cs = np.nonzero(d == 1)
    re, ce = np.nonzero(d == -1)
    # nonzero scans row-major, so starts and stops pair up in order
    assert np.array_equal(rs, re)
    return rs, cs, ce


def grid_faces(m: OccupancyMap) -> GridFaces:
    """Merged boundary faces between occupied and non-occupied cells (outside = empty)."""
    occ = np.zeros((m.height + 2, m.width + 2), dtype=bool)
    occ[1:-1, 1:-1] = m.occupied
    res = m.resolution
    parts: list[tuple[bool, FloatArray, FloatArray, FloatArray, float]] = []
    # vertical faces: between columns j-1 and j of the padded grid (x = origin + (j-1) res)
    left, right = occ[:, :-1], occ[:, 1:]
    for mask, normal in ((right & ~left, -1.0), (left & ~right, 1.0)):
        # runs along y: transpose so the run axis is 1; rows of the transpose = boundary index
        col, s, e = _runs(mask.T)
        parts.append((True, (m.origin_x + col * res).astype(np.float64),
                      (m.origin_y + (s - 1) * res).astype(np.float64),
                      (m.origin_y + (e - 1) * res).astype(np.float64), normal))
    below, above = occ[:-1, :], occ[1:, :]
    for mask, normal in ((above & ~below, -1.0), (below & ~above, 1.0)):
        row, s, e = _runs(mask)
        parts.append((False, (m.origin_y + row * res).astype(np.float64),
                      (m.origin_x + (s - 1) * res).astype(np.float64),
                      (m.origin_x + (e - 1) * res).astype(np.float64), normal))
    return GridFaces(
        vertical=np.concatenate([np.full(p[1].shape, p[0]) for p in parts]),
        coord=np.concatenate([p[1] for p in parts]).astype(np.float64),
        lo=np.concatenate([p[2] for p in parts]).astype(np.float64),
        hi=np.concatenate([p[3] for p in parts]).astype(np.float64),
        normal=np.concatenate([np.full(p[1].shape, p[4]) for p in parts]),
    )


class Laser:
    """Ray-casting laser on a world grid (the truth). ``scan(pose) -> ranges`` (m)."""

    def __init__(self, world: OccupancyMap, config: LaserConfig | None = None) -> None:
        self.world = world
        self.config = config if config is not None else LaserConfig()
        self.faces = grid_faces(world)
        f = self.faces
        # per face: (a_x, a_y) and (b_x, b_y) end points in world coordinates
        self._ax = np.where(f.vertical, f.coord, f.lo)
        self._ay = np.where(f.vertical, f.lo, f.coord)
        self._bx = np.where(f.vertical, f.coord, f.hi)
        self._by = np.where(f.vertical, f.hi, f.coord)
        self._angles = self.config.angles()
        self._compiled_trig = libm.compiled_trig_is_numpy()

    def make_scan(self, t: float, pose: Pose2D) -> LaserScan:
        """A :class:`LaserScan` at time ``t`` (s) for the base pose."""
        c = self.config
        return LaserScan(t, c.angle_min, c.angle_increment, self.scan(pose), c.range_min,
                         c.range_max)

    def scan(self, pose: Pose2D) -> FloatArray:
        """Ranges (m) for all beams from the robot base pose (world frame).

        If the laser origin is inside an occupied cell every beam returns ``range_min``.
        One compiled call (:func:`laser_kernels.scan`) where compiled trigonometry equals
        numpy's (:func:`libm.compiled_trig_is_numpy`), else :meth:`scan_numpy_trig`;
        bit-identical to :meth:`scan_numpy`.
        """
        if not self._compiled_trig:
            return self.scan_numpy_trig(pose)
        cfg = self.config
        lx, ly = cfg.origin(pose)
        f, w = self.faces, self.world
        return laser_kernels.scan(
            lx, ly, pose.theta, w.data, w.origin_x, w.origin_y, w.resolution, f.vertical,
            f.coord, f.normal, self._ax, self._ay, self._bx, self._by, self._angles, _ANGLE_EPS,
            cfg.angle_min, cfg.angle_increment, cfg.range_min, cfg.range_max)

    def scan_numpy_trig(self, pose: Pose2D) -> FloatArray:
        """:meth:`scan` with the face end points' angles (``arctan2``) and the beams' cos /
        sin in numpy, the culling, the (face, beam) expansion and nearest-hit selection
        compiled (:mod:`laser_kernels`); bit-identical to :meth:`scan_numpy`."""
        cfg = self.config
        lx, ly = cfg.origin(pose)
        n = self._angles.shape[0]
        if self.world.value_at(lx, ly) == 100:
            return np.full(n, cfg.range_min)
        out = np.full(n, np.inf)
        f = self.faces
        gap, sel, day, dax, dby, dbx = laser_kernels.cull(
            lx, ly, cfg.range_max, f.vertical, f.coord, f.normal, self._ax, self._ay, self._bx,
            self._by)
        th = pose.theta
        if sel.size:
            a0 = np.arctan2(day, dax) - th
            a1 = np.arctan2(dby, dbx) - th
            ang = th + self._angles
            laser_kernels.intervals_zbuffer(
                out, sel, a0, a1, _ANGLE_EPS, f.vertical, gap, np.cos(ang), np.sin(ang),
                cfg.angle_min, cfg.angle_increment, cfg.range_min, cfg.range_max)
            return out
        np.clip(out, cfg.range_min, cfg.range_max, out=out)
        return out

    def scan_numpy(self, pose: Pose2D) -> FloatArray:
        """The numpy reference of :meth:`scan` (the same ranges, bit for bit)."""
        cfg = self.config
        lx, ly = cfg.origin(pose)
        n = self._angles.shape[0]
        if self.world.value_at(lx, ly) == 100:
            return np.full(n, cfg.range_min)
        out = np.full(n, np.inf)
        f = self.faces
        lp = np.where(f.vertical, lx, ly)  # laser coordinate across each face's line
        gap = f.coord - lp
        keep = (gap * f.normal < 0.0) & (np.abs(gap) < cfg.range_max)
        sel = np.flatnonzero(keep)
        if sel.size:
            th = pose.theta
            a0 = np.arctan2(self._ay[sel] - ly, self._ax[sel] - lx) - th
            a1 = np.arctan2(self._by[sel] - ly, self._bx[sel] - lx) - th
            a0 = (a0 + np.pi) % (2.0 * np.pi) - np.pi
            span = (a1 - a0 + np.pi) % (2.0 * np.pi) - np.pi
            lo = a0 + np.minimum(span, 0.0) - _ANGLE_EPS
            hi = a0 + np.maximum(span, 0.0) + _ANGLE_EPS
            amin, inc = cfg.angle_min, cfg.angle_increment
            # an interval may straddle +-pi: test it and its 2 pi shifts
            los = np.concatenate((lo, lo + 2.0 * np.pi, lo - 2.0 * np.pi))
            his = np.concatenate((hi, hi + 2.0 * np.pi, hi - 2.0 * np.pi))
            k0 = np.maximum(np.ceil((los - amin) / inc), 0.0).astype(np.intp)
            k1 = np.minimum(np.floor((his - amin) / inc), n - 1).astype(np.intp)
            cnt = np.maximum(k1 - k0 + 1, 0)
            total = int(cnt.sum())
            if total:
                face = np.repeat(np.tile(sel, 3), cnt)
                start = np.repeat(k0 - (np.cumsum(cnt) - cnt), cnt)
                beam = start + np.arange(total)
                ang = th + self._angles
                dirs = np.where(f.vertical[face], np.cos(ang)[beam], np.sin(ang)[beam])
                dist = gap[face] / dirs
                np.minimum.at(out, beam, dist)
        np.clip(out, cfg.range_min, cfg.range_max, out=out)
        return out
