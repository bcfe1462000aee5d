"""Small synthetic occupancy grids for tests and benchmarks (no arena files needed)."""

from __future__ import annotations

import numpy as np

from ocu_server.arena.occupancy import OCCUPIED, OccupancyMap


def empty_map(width_m: float, height_m: float, resolution: float = 0.025,
              origin_x: float = 0.0, origin_y: float = 0.0) -> OccupancyMap:
    """An all-free grid of the given size (m)."""
    w = round(width_m / resolution)
    h = round(height_m / resolution)
    return OccupancyMap(np.zeros((h, w), dtype=np.int8), resolution, origin_x, origin_y)


def fill_rect(m: OccupancyMap, x0: float, y0: float, x1: float, y1: float) -> None:
    """Mark as occupied every cell whose centre lies in [x0, x1] x [y0, y1] (world m)."""
    xs, ys = m.cell_to_world(np.arange(m.width), np.arange(m.height))
    cols = (xs >= x0) & (xs <= x1)
    rows = (ys >= y0) & (ys <= y1)
    m.data[np.ix_(rows, cols)] = OCCUPIED


def fill_disc(m: OccupancyMap, cx: float, cy: float, r: float) -> None:
    """Mark as occupied every cell whose centre lies within ``r`` m of (cx, cy)."""
    xs, ys = m.cell_to_world(np.arange(m.width), np.arange(m.height))
    inside = (xs[None, :] - cx) ** 2 + (ys[:, None] - cy) ** 2 <= r * r
    m.data[inside] = OCCUPIED


def square_room(size_m: float = 4.0, wall_m: float = 0.1, margin_m: float = 0.5,
                resolution: float = 0.025) -> OccupancyMap:
    """A closed square room: inner free area [0, size]^2 (world m), walls ``wall_m`` thick."""
    m = empty_map(size_m + 2 * margin_m, size_m + 2 * margin_m, resolution,
                  -margin_m, -margin_m)
    t = wall_m
    fill_rect(m, -t, -t, size_m + t, 0.0 - 1e-9)
    fill_rect(m, -t, size_m + 1e-9, size_m + t, size_m + t)
    fill_rect(m, -t, -t, 0.0 - 1e-9, size_m + t)
    fill_rect(m, size_m + 1e-9, -t, size_m + t, size_m + t)
    return m


def maze_map(resolution: float = 0.025) -> OccupancyMap:
    """A structured ~10.75 x 13.5 m office-like map (430 x 540 cells at 0.025 m)."""
    m = empty_map(10.75, 13.5, resolution)
    W, H = 10.75, 13.5  # noqa: N806
    t = 0.1
    # outer walls
    fill_rect(m, 0.0, 0.0, W, t)
    fill_rect(m, 0.0, H - t, W, H)
    fill_rect(m, 0.0, 0.0, t, H)
    fill_rect(m, W - t, 0.0, W, H)
    # interior walls with door gaps
    fill_rect(m, 0.0, 4.5, 4.0, 4.5 + t)
    fill_rect(m, 5.0, 4.5, W, 4.5 + t)
    fill_rect(m, 0.0, 9.0, 6.5, 9.0 + t)
    fill_rect(m, 7.5, 9.0, W, 9.0 + t)
    fill_rect(m, 3.5, 0.0, 3.5 + t, 2.5)
    fill_rect(m, 7.0, 1.5, 7.0 + t, 4.5)
    fill_rect(m, 5.0, 6.0, 5.0 + t, 9.0)
    fill_rect(m, 2.5, 11.0, 2.5 + t, H)
    # furniture-like blocks and pillars
    fill_rect(m, 1.0, 6.0, 2.2, 7.0)
    fill_rect(m, 8.0, 6.5, 9.5, 7.2)
    fill_rect(m, 5.5, 1.0, 6.0, 1.5)
    fill_disc(m, 2.0, 2.0, 0.2)
    fill_disc(m, 8.5, 11.5, 0.3)
    fill_disc(m, 4.5, 11.0, 0.15)
    return m
