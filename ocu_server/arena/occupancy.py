"""Occupancy grids in the ROS ``nav_msgs/OccupancyGrid`` convention.

``data[iy, ix]`` holds 100 (occupied), 0 (free) or -1 (unknown). Row 0 is the *lowest* y, i.e. the
map image flipped vertically, exactly as ROS map_server publishes it. The world position of the
lower-left corner of cell (0, 0) is ``(origin_x, origin_y)``; cells are ``resolution`` metres wide.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ocu_server.grid import GridPlacement

OCCUPIED = np.int8(100)
FREE = np.int8(0)
UNKNOWN = np.int8(-1)

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]


@dataclass(eq=False)
class OccupancyMap(GridPlacement):
    """A 2D occupancy grid with its placement in the world frame (m)."""

    data: npt.NDArray[np.int8]
    resolution: float
    origin_x: float = 0.0
    origin_y: float = 0.0

    def __post_init__(self) -> None:
        if self.data.ndim != 2 or self.data.size == 0:
            raise ValueError("occupancy data must be a non-empty 2D array")
        if not (self.resolution > 0.0 and np.isfinite(self.resolution)):
            raise ValueError(
                f"resolution must be a positive number of metres, got {self.resolution}")
        self.data = np.ascontiguousarray(self.data, dtype=np.int8)

    # -- size ---------------------------------------------------------------------------
    @property
    def width_m(self) -> float:
        return self.width * self.resolution

    @property
    def height_m(self) -> float:
        return self.height * self.resolution

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the grid in the world frame (m)."""
        return (self.origin_x, self.origin_y,
                self.origin_x + self.width_m, self.origin_y + self.height_m)

    # -- masks --------------------------------------------------------------------------
    @property
    def occupied(self) -> npt.NDArray[np.bool_]:
        return np.asarray(self.data == OCCUPIED)

    @property
    def free(self) -> npt.NDArray[np.bool_]:
        return np.asarray(self.data == FREE)

    @property
    def unknown(self) -> npt.NDArray[np.bool_]:
        return np.asarray(self.data == UNKNOWN)

    # -- coordinates (world_to_cell, cell_to_world, in_bounds: GridPlacement) -----------
    def value_at(self, x: float, y: float) -> int:
        """Cell value at a world point; out of the grid counts as unknown (-1)."""
        ix, iy = self.world_to_cell(x, y)
        if not bool(self.in_bounds(ix, iy)):
            return int(UNKNOWN)
        return int(self.data[int(iy), int(ix)])

    def copy(self) -> OccupancyMap:
        return OccupancyMap(self.data.copy(), self.resolution, self.origin_x, self.origin_y)

    # -- export -------------------------------------------------------------------------
    def to_image(self) -> npt.NDArray[np.uint8]:
        """Greyscale image, row 0 = top (max y): occupied 0, free 254, unknown 205 (map_saver)."""
        img = np.full(self.data.shape, 205, dtype=np.uint8)
        img[self.data == FREE] = 254
        img[self.data == OCCUPIED] = 0
        return np.ascontiguousarray(img[::-1])

    def to_png(self) -> bytes:
        """The map as PNG bytes (see :meth:`to_image`)."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(self.to_image(), mode="L").save(buf, format="PNG", optimize=True)
        return buf.getvalue()
