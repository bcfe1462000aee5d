"""Placement of a 2D grid in the world frame, shared by occupancy maps and costmaps.

``data[iy, ix]``: row 0 is the lowest y (ROS ``OccupancyGrid`` order). The lower-left corner of
cell (0, 0) is at ``(origin_x, origin_y)`` (m); cells are ``resolution`` metres wide.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


class GridPlacement:
    """Mixin: size and world <-> cell conversions of a grid with ``data``, ``resolution``,
    ``origin_x`` and ``origin_y`` attributes."""

    data: npt.NDArray[Any]
    resolution: float
    origin_x: float
    origin_y: float

    @property
    def height(self) -> int:
        """Number of rows (cells along y)."""
        return int(self.data.shape[0])

    @property
    def width(self) -> int:
        """Number of columns (cells along x)."""
        return int(self.data.shape[1])

    def world_to_cell(self, x: npt.ArrayLike, y: npt.ArrayLike) -> tuple[IntArray, IntArray]:
        """Cell indices (ix, iy) containing world points (m); may be out of bounds."""
        ix = np.floor((np.asarray(x, dtype=np.float64) - self.origin_x) / self.resolution)
        iy = np.floor((np.asarray(y, dtype=np.float64) - self.origin_y) / self.resolution)
        return ix.astype(np.intp), iy.astype(np.intp)

    def cell_to_world(self, ix: npt.ArrayLike, iy: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """World coordinates (m) of cell centres."""
        x = self.origin_x + (np.asarray(ix, dtype=np.float64) + 0.5) * self.resolution
        y = self.origin_y + (np.asarray(iy, dtype=np.float64) + 0.5) * self.resolution
        return x, y

    def in_bounds(self, ix: npt.ArrayLike, iy: npt.ArrayLike) -> npt.NDArray[np.bool_]:
        """Whether cell indices lie inside the grid."""
        ixa, iya = np.asarray(ix), np.asarray(iy)
        return np.asarray((ixa >= 0) & (ixa < self.width) & (iya >= 0) & (iya < self.height))
