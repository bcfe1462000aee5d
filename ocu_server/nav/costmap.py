"""ROS costmap_2d-style cost grids: static layer + inflation, and a rolling local costmap.

Cost values (uint8) follow costmap_2d: 0 free .. 252 inflated, 253 inscribed (the robot centre
here means a certain collision), 254 lethal (an obstacle cell), 255 no information (unknown).
Grids are world-aligned, ``data[iy, ix]``, row 0 = lowest y (as :class:`OccupancyMap`); the world
position of the lower-left corner of cell (0, 0) is ``(origin_x, origin_y)`` (m).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from scipy import ndimage

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D
from ocu_server.grid import GridPlacement
from ocu_server.nav import edt_kernels, kernels

FREE_SPACE = 0
MAX_NON_OBSTACLE = 252
INSCRIBED = 253
LETHAL = 254
NO_INFORMATION = 255

P3DX_FOOTPRINT: tuple[tuple[float, float], ...] = (
    (0.22, 0.21), (0.22, -0.21), (-0.23, -0.21), (-0.23, 0.21))
"""Pioneer 3-DX footprint corners (m, robot frame: x forward, y left)."""

LASER_OFFSET = Pose2D(-0.15, 0.0, 0.0)
"""Laser pose in the robot frame (m, rad): 0.15 m behind the base centre."""

U8Array = npt.NDArray[np.uint8]
F32Array = npt.NDArray[np.float32]
F64Array = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


def inscribed_radius(footprint: tuple[tuple[float, float], ...]) -> float:
    """Radius (m) of the largest origin-centred circle inside the footprint polygon."""
    pts = np.asarray(footprint, dtype=np.float64)
    a, b = pts, np.roll(pts, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", -a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    closest = a + t[:, None] * ab
    return float(np.min(np.hypot(closest[:, 0], closest[:, 1])))


def circumscribed_radius(footprint: tuple[tuple[float, float], ...]) -> float:
    """Radius (m) of the smallest origin-centred circle containing the footprint."""
    pts = np.asarray(footprint, dtype=np.float64)
    return float(np.max(np.hypot(pts[:, 0], pts[:, 1])))


def cost_of_distance(distance: npt.ArrayLike, inscribed: float, inflation_radius: float,
                     cost_scaling_factor: float) -> U8Array:
    """costmap_2d ``computeCost``: cost of a cell at ``distance`` (m) from the nearest obstacle."""
    d = np.asarray(distance, dtype=np.float64)
    eps = 1e-6  # distances come from float32 cell counts x resolution: 22 x 0.025 is 0.55
    cost = np.zeros(d.shape, dtype=np.uint8)
    band = (d > inscribed + eps) & (d <= inflation_radius + eps)  # the decaying part only
    if band.any():
        cost[band] = np.floor(MAX_NON_OBSTACLE * np.exp(-cost_scaling_factor
                                                        * (d[band] - inscribed)))
    cost[d <= inscribed + eps] = INSCRIBED
    cost[d <= 0.0] = LETHAL
    return cost


SQ_FAR = np.int32(2**31 - 1)
"""Squared cell distance of a cell with no obstacle anywhere (its distance is ``inf``)."""


def inflate(obstacles: BoolArray, resolution: float, inscribed_radius: float,
            inflation_radius: float = 0.55, cost_scaling_factor: float = 10.0,
            unknown: BoolArray | None = None) -> tuple[U8Array, F32Array]:
    """Inflate lethal cells with the costmap_2d formula.

    Returns ``(cost, distance)``: uint8 costs (254 on obstacles, 253 within ``inscribed_radius``,
    ``floor(252 exp(-k (d - r_ins)))`` out to ``inflation_radius``, then 0; ``unknown`` cells, if
    given and not within the inscribed radius, become 255) and the float32 distance (m) from each
    cell centre to the nearest obstacle *or unknown* cell centre (``inf`` if none) — what the
    local planner's footprint must keep clear of.
    """
    cost, dist, _ = inflate_sq(obstacles, resolution, inscribed_radius, inflation_radius,
                               cost_scaling_factor, unknown)
    return cost, dist


def inflate_sq(obstacles: BoolArray, resolution: float, inscribed_radius: float,
               inflation_radius: float = 0.55, cost_scaling_factor: float = 10.0,
               unknown: BoolArray | None = None) -> tuple[U8Array, F32Array,
                                                          npt.NDArray[np.int32]]:
    """:func:`inflate`, plus the squared distance in cells (int32) the distance was taken from:
    ``distance == sqrt(float32(sq)) * float32(resolution)`` in float32 everywhere, and
    ``sq == SQ_FAR`` where the distance is ``inf`` (what :class:`Costmap.sq_distance` holds)."""
    if obstacles.any():
        sq = _squared_cell_distance(obstacles)
        # float32 sqrt of an exact integer is the correctly rounded float64 one, rounded
        dist = np.sqrt(sq.astype(np.float32)) * np.float32(resolution)
        # Cost by table look-up on the integer squared cell distance (the same float32
        # distances go through the formula, so the costs are identical, without the exp).
        lut = _cost_table(resolution, inscribed_radius, inflation_radius, cost_scaling_factor)
        cost = lut.take(np.minimum(sq, lut.size - 1))
    else:
        sq = np.full(obstacles.shape, SQ_FAR, dtype=np.int32)
        dist = np.full(obstacles.shape, np.inf, dtype=np.float32)
        cost = cost_of_distance(dist, inscribed_radius, inflation_radius, cost_scaling_factor)
    if unknown is not None and unknown.any():
        cost[unknown & (cost < INSCRIBED)] = NO_INFORMATION
        if _exposed(unknown, obstacles):
            sq = _squared_cell_distance(obstacles | unknown)
            dist = np.sqrt(sq.astype(np.float32)) * np.float32(resolution)
        else:  # unknown only behind obstacles: nothing free is nearer to it than to them
            dist[unknown] = 0.0  # ``dist`` and ``sq`` are fresh arrays
            sq[unknown] = 0
    return cost, dist, sq


def _squared_cell_distance(obstacles: BoolArray) -> npt.NDArray[np.int32]:
    """Squared Euclidean distance (cells^2, int32) from each cell to the nearest ``obstacles``
    cell (at least one must exist): the same values as scipy's ``distance_transform_edt``
    squared, exactly, from a compiled exact transform (:func:`edt_kernels.squared_edt`, ~10x
    faster than scipy's feature transform on the local window)."""
    return edt_kernels.squared_edt(np.ascontiguousarray(obstacles, dtype=np.bool_))


@functools.lru_cache(maxsize=16)
def _cost_table(resolution: float, inscribed_radius: float, inflation_radius: float,
                cost_scaling_factor: float) -> U8Array:
    """Cost (uint8) of each squared distance in cells, 0 .. L - 1; the last entry (and every
    larger squared distance) lies beyond the inflation radius, so its cost is 0."""
    n = math.ceil(inflation_radius / resolution) + 2
    sq = np.arange(n * n + 1, dtype=np.float64)
    d = np.sqrt(sq).astype(np.float32) * np.float32(resolution)
    table = cost_of_distance(d, inscribed_radius, inflation_radius, cost_scaling_factor)
    table.setflags(write=False)
    return table


def _exposed(unknown: BoolArray, obstacles: BoolArray) -> bool:
    """Whether an unknown cell touches (8-neighbourhood) a cell that is neither unknown nor an
    obstacle."""
    open_ = ~(unknown | obstacles)
    # 3 x 3 dilation of ``unknown``, separably (rows then columns); it includes the centre,
    # which is unknown and therefore never open.
    rows = unknown.copy()
    rows[1:] |= unknown[:-1]
    rows[:-1] |= unknown[1:]
    near = rows.copy()
    near[:, 1:] |= rows[:, :-1]
    near[:, :-1] |= rows[:, 1:]
    return bool(np.any(near & open_))


class CostmapConfig(BaseModel):
    """Costmap parameters (2017 experiment: inflation 0.55 m, cells 0.025 m, window 4 x 4 m)."""

    model_config = ConfigDict(extra="forbid")

    resolution: float = Field(0.025, gt=0.0, le=1.0, description="cell size (m)")
    inflation_radius: float = Field(0.55, ge=0.0, le=5.0, description="m")
    cost_scaling_factor: float = Field(10.0, ge=0.0, le=100.0, description="1/m")
    footprint: tuple[tuple[float, float], ...] = Field(P3DX_FOOTPRINT, min_length=3)
    unknown_is_lethal: bool = Field(
        False, description="static unknown cells become lethal (and inflated) instead of 255")
    window_size: float = Field(4.0, gt=0.5, le=20.0, description="local window side (m)")
    obstacle_range: float = Field(4.0, gt=0.0, le=30.0, description="max marking range (m)")
    raytrace_range: float = Field(4.0, gt=0.0, le=30.0, description="max clearing range (m)")
    use_static_layer: bool = Field(True, description="local costmap includes the static map")
    footprint_clearing_enabled: bool = Field(
        True, description="laser marks under the robot's footprint are cleared (ObstacleLayer)")

    @property
    def inscribed_radius(self) -> float:
        return inscribed_radius(self.footprint)

    @property
    def circumscribed_radius(self) -> float:
        return circumscribed_radius(self.footprint)


@dataclass(frozen=True, slots=True)
class WindowSource:
    """Where a costmap's local window lies in arrays that hold it (:meth:`Costmap.window_source`):
    window cell (ix, iy), ``0 <= ix < width``, ``0 <= iy < height``, is
    ``data[iy + off_y, ix + off_x]`` (likewise ``distance``, ``sq_distance``); the window's
    cell (0, 0) has its lower-left corner at (origin_x, origin_y) (m). The same values as
    :meth:`Costmap.window`'s copy, without the copy. Read only."""

    data: U8Array
    distance: F32Array
    sq_distance: npt.NDArray[np.int32]
    off_x: int
    off_y: int
    width: int
    height: int
    origin_x: float
    origin_y: float
    resolution: float


@dataclass(eq=False)
class Costmap(GridPlacement):
    """A uint8 cost grid placed in the world frame, with distances (m) to the obstacles."""

    data: U8Array
    resolution: float
    origin_x: float
    origin_y: float
    distance: F32Array | None = None
    """Distance (m) from each cell centre to the nearest lethal or unknown cell (inf if none)."""
    sq_distance: npt.NDArray[np.int32] | None = None
    """Squared distance (cells^2) that :attr:`distance` was computed from (``SQ_FAR`` where it is
    inf), if it was: lets the local planner cost distances by table look-up. Optional."""

    def cost_at(self, x: npt.ArrayLike, y: npt.ArrayLike) -> U8Array:
        """Costs at world points (m); outside the grid = 255 (no information)."""
        xa = np.asarray(x, dtype=np.float64)
        ya = np.asarray(y, dtype=np.float64)
        if xa.ndim == 1 and xa.shape == ya.shape and self.data.flags.c_contiguous:
            # compiled (the same cells: floor((x - origin) / res), as world_to_cell)
            return kernels.costs_at(self.data, self.origin_x, self.origin_y, self.resolution,
                                    np.ascontiguousarray(xa), np.ascontiguousarray(ya))
        ix, iy = self.world_to_cell(x, y)
        inside = (ix >= 0) & (ix < self.width) & (iy >= 0) & (iy < self.height)
        out = np.full(ix.shape, NO_INFORMATION, dtype=np.uint8)
        out[inside] = self.data[iy[inside], ix[inside]]
        return out

    def window(self, cx: float, cy: float, size: float) -> Costmap:
        """A world-aligned ``size`` x ``size`` m sub-grid centred near (cx, cy) (m).

        Cells outside this costmap are 255 with distance ``inf``. If this costmap is already
        no larger than the requested window it is returned unchanged.
        """
        n = round(size / self.resolution)
        if self.width <= n and self.height <= n:
            return self
        ix0 = round((cx - self.origin_x) / self.resolution) - n // 2
        iy0 = round((cy - self.origin_y) / self.resolution) - n // 2
        data = np.full((n, n), NO_INFORMATION, dtype=np.uint8)
        dist = np.full((n, n), np.inf, dtype=np.float32)
        sq = np.full((n, n), SQ_FAR, dtype=np.int32) if self.sq_distance is not None else None
        sx0, sy0 = max(ix0, 0), max(iy0, 0)
        sx1, sy1 = min(ix0 + n, self.width), min(iy0 + n, self.height)
        if sx1 > sx0 and sy1 > sy0:
            dst = (slice(sy0 - iy0, sy1 - iy0), slice(sx0 - ix0, sx1 - ix0))
            data[dst] = self.data[sy0:sy1, sx0:sx1]
            if self.distance is not None:
                dist[dst] = self.distance[sy0:sy1, sx0:sx1]
            if sq is not None and self.sq_distance is not None:
                sq[dst] = self.sq_distance[sy0:sy1, sx0:sx1]
        if self.distance is None:
            dist = _distance_from_cost(data, self.resolution)
            sq = None
        return Costmap(data, self.resolution, self.origin_x + ix0 * self.resolution,
                       self.origin_y + iy0 * self.resolution, dist, sq)

    def window_source(self, cx: float, cy: float, size: float) -> WindowSource | None:
        """:meth:`window` ``(cx, cy, size)`` as a :class:`WindowSource` (None if this costmap
        has no squared distances): this costmap's own arrays if it is no larger than the
        window, else a padded copy made once (:meth:`_padded`, a static map) or, failing
        that, the window's copy."""
        if self.distance is None or self.sq_distance is None:
            return None
        res = self.resolution
        n = round(size / res)
        w, h = self.width, self.height
        if w <= n and h <= n:
            return WindowSource(self.data, self.distance, self.sq_distance, 0, 0, w, h,
                                self.origin_x, self.origin_y, res)
        ix0 = round((cx - self.origin_x) / res) - n // 2
        iy0 = round((cy - self.origin_y) / res) - n // 2
        pad = self._padded(n)
        if pad is not None:
            data, dist, sq, p = pad
            if -p <= ix0 and ix0 + n <= w + p and -p <= iy0 and iy0 + n <= h + p:
                return WindowSource(data, dist, sq, ix0 + p, iy0 + p, n, n,
                                    self.origin_x + ix0 * res, self.origin_y + iy0 * res, res)
        win = self.window(cx, cy, size)
        assert win.distance is not None and win.sq_distance is not None
        return WindowSource(win.data, win.distance, win.sq_distance, 0, 0, win.width,
                            win.height, win.origin_x, win.origin_y, res)

    def _padded(self, n: int) -> tuple[U8Array, F32Array, npt.NDArray[np.int32], int] | None:
        """This costmap's (data, distance, sq_distance) with ``p`` cells of 255 / inf /
        ``SQ_FAR`` around them, and ``p`` (>= ``n``); None: not kept (a costmap whose arrays
        may change; :class:`StaticCostmap` keeps one)."""
        return None


def _distance_from_cost(data: U8Array, resolution: float) -> F32Array:
    lethal = (data == LETHAL) | (data == NO_INFORMATION)
    if not lethal.any():
        return np.full(data.shape, np.inf, dtype=np.float32)
    dist: F32Array = ndimage.distance_transform_edt(~lethal).astype(np.float32)
    return dist * np.float32(resolution)


def resample_map(world_map: OccupancyMap, resolution: float) -> OccupancyMap:
    """Resample an occupancy map to ``resolution`` (m/cell), conservatively.

    Each target cell takes the worst source cell it overlaps (occupied > unknown > free), so thin
    walls survive down-sampling; up-sampling is an exact nearest-cell copy.
    """
    if math.isclose(world_map.resolution, resolution, rel_tol=1e-9):
        return world_map
    w = max(1, round(world_map.width_m / resolution))
    h = max(1, round(world_map.height_m / resolution))
    ratio = resolution / world_map.resolution
    rank = np.zeros(world_map.data.shape, dtype=np.uint8)  # 2 occupied, 1 unknown, 0 free
    rank[world_map.unknown] = 1
    rank[world_map.occupied] = 2
    if ratio > 1.0:  # coarser: max over the source cells each target cell overlaps
        cols = np.minimum(np.floor(np.arange(w) * ratio + 1e-9).astype(np.intp),
                          world_map.width - 1)
        rows = np.minimum(np.floor(np.arange(h) * ratio + 1e-9).astype(np.intp),
                          world_map.height - 1)
        r = np.maximum.reduceat(np.maximum.reduceat(rank, rows, axis=0), cols, axis=1)
    else:  # finer: nearest source cell of each target cell centre
        cols = np.minimum(np.floor((np.arange(w) + 0.5) * ratio).astype(np.intp),
                          world_map.width - 1)
        rows = np.minimum(np.floor((np.arange(h) + 0.5) * ratio).astype(np.intp),
                          world_map.height - 1)
        r = rank[np.ix_(rows, cols)]
    out = np.zeros((h, w), dtype=np.int8)
    out[r == 1] = -1
    out[r == 2] = 100
    return OccupancyMap(out, resolution, world_map.origin_x, world_map.origin_y)


@dataclass(eq=False)
class StaticCostmap(Costmap):
    """Static layer (occupied -> lethal, unknown -> 255 or lethal) plus inflation."""

    config: CostmapConfig = field(default_factory=CostmapConfig)
    lethal_mask: BoolArray | None = None
    unknown_mask: BoolArray | None = None
    _pad: tuple[U8Array, F32Array, npt.NDArray[np.int32], int] | None = field(
        default=None, init=False, repr=False)

    def __getstate__(self) -> dict[str, object]:
        """Pickled without the padded copy (rebuilt on first use: 6 MB for sim_maze)."""
        state = dict(self.__dict__)
        state["_pad"] = None
        return state

    def _padded(self, n: int) -> tuple[U8Array, F32Array, npt.NDArray[np.int32], int] | None:
        """The static map's arrays padded by ``n`` cells (255, inf, ``SQ_FAR``: what
        :meth:`Costmap.window` fills in off the map), made on the first call: a local window
        is then a part of them (:meth:`window_source`), not a copy. The static layer is not
        modified after :meth:`from_map` (a changed map is a new ``StaticCostmap``)."""
        if self.distance is None or self.sq_distance is None:
            return None
        if self._pad is None or self._pad[3] < n:
            h, w = self.height, self.width
            data = np.full((h + 2 * n, w + 2 * n), NO_INFORMATION, dtype=np.uint8)
            dist = np.full((h + 2 * n, w + 2 * n), np.inf, dtype=np.float32)
            sq = np.full((h + 2 * n, w + 2 * n), SQ_FAR, dtype=np.int32)
            data[n:n + h, n:n + w] = self.data
            dist[n:n + h, n:n + w] = self.distance
            sq[n:n + h, n:n + w] = self.sq_distance
            self._pad = (data, dist, sq, n)
        return self._pad

    @classmethod
    def from_map(cls, world_map: OccupancyMap, config: CostmapConfig | None = None
                 ) -> StaticCostmap:
        """Build the static + inflation costmap of ``world_map`` at ``config.resolution``."""
        cfg = config or CostmapConfig()
        m = resample_map(world_map, cfg.resolution)
        lethal = m.occupied.copy()
        unknown = m.unknown.copy()
        if cfg.unknown_is_lethal:
            lethal |= unknown
            unknown[:] = False
        cost, dist, sq = inflate_sq(lethal, cfg.resolution, cfg.inscribed_radius,
                                    cfg.inflation_radius, cfg.cost_scaling_factor, unknown)
        return cls(cost, cfg.resolution, m.origin_x, m.origin_y, dist, sq, config=cfg,
                   lethal_mask=lethal, unknown_mask=unknown)


class LocalCostmap:
    """Rolling ``window_size`` square costmap centred on the robot, marked/cleared by the laser.

    Marking: scan end points closer than ``obstacle_range`` (and not at the sensor's maximum
    range) become obstacles. Clearing: every window cell that lies within the laser's field of
    view, closer than both ``raytrace_range`` and the range measured by the beam pointing at it,
    is cleared. This polar look-up is the vectorised equivalent of raytracing free space along
    each beam (O(cells) instead of O(beams x samples)); with 0.25 deg beams a 4 m beam is denser
    than the 0.025 m grid. The obstacle layer persists between updates (rolling with the window)
    until cleared, like costmap_2d's ObstacleLayer. The static layer is added underneath, then
    everything is inflated.
    """

    def __init__(self, config: CostmapConfig | None = None,
                 static_map: StaticCostmap | None = None) -> None:
        self.config = config or CostmapConfig()
        self.static = static_map
        self.n = round(self.config.window_size / self.config.resolution)
        self._r_ins = self.config.inscribed_radius
        # footprint clearing's cell radius (the config's radius is computed on each access)
        self._k_foot = math.ceil(self.config.circumscribed_radius / self.config.resolution) + 1
        poly = np.asarray(self.config.footprint, dtype=np.float64)
        self._area2 = float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1)
                                   - np.roll(poly[:, 0], -1) * poly[:, 1]))
        self._edges = [((float(a[0]), float(a[1])), (float(b[0]), float(b[1])))
                       for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True)]
        self._edge_array: F64Array = np.array([[ax, ay, bx, by] for (ax, ay), (bx, by)
                                               in self._edges], dtype=np.float64)
        self._obstacles: BoolArray = np.zeros((self.n, self.n), dtype=np.bool_)
        self._ix0: int | None = None
        self._iy0: int | None = None
        self._costmap: Costmap | None = None
        self._built_key: tuple[int, int] | None = None
        self._built_obstacles: BoolArray = self._obstacles.copy()
        self._spare: BoolArray = self._obstacles.copy()  # the roll's other buffer
        self._lethal: BoolArray = self._obstacles.copy()  # the rebuild's masks (scratch)
        self._unknown: BoolArray = self._obstacles.copy()
        self._no_mask: BoolArray = np.zeros((0, 0), dtype=np.bool_)
        self._lut = _cost_table(self.config.resolution, self._r_ins,
                                self.config.inflation_radius, self.config.cost_scaling_factor)
        # World-aligned grid, aligned with the static costmap's cells when there is one.
        self._gx = static_map.origin_x if static_map is not None else 0.0
        self._gy = static_map.origin_y if static_map is not None else 0.0

    @property
    def costmap(self) -> Costmap:
        """The latest inflated window (all 255 before the first update)."""
        if self._costmap is None:
            res = self.config.resolution
            return Costmap(np.full((self.n, self.n), NO_INFORMATION, np.uint8), res, 0.0, 0.0,
                           np.full((self.n, self.n), np.inf, np.float32))
        return self._costmap

    @property
    def obstacles(self) -> BoolArray:
        """The obstacle layer (bool, window cells) — a copy."""
        return self._obstacles.copy()

    def clear(self, keep_within: float | None = None) -> None:
        """Recovery reset: forget laser obstacles (outside a ``keep_within`` m square if given)."""
        if keep_within is None or self._ix0 is None:
            self._obstacles[:] = False
        else:
            half = round(keep_within / 2.0 / self.config.resolution)
            c = self.n // 2
            keep = np.zeros_like(self._obstacles)
            keep[max(c - half, 0):c + half, max(c - half, 0):c + half] = True
            self._obstacles &= keep
        self._rebuild()

    def _roll_to(self, pose: Pose2D) -> None:
        res = self.config.resolution
        ix0 = math.floor((pose.x - self._gx) / res) - self.n // 2
        iy0 = math.floor((pose.y - self._gy) / res) - self.n // 2
        if self._ix0 is not None and self._iy0 is not None:
            dx, dy = ix0 - self._ix0, iy0 - self._iy0
            if dx or dy:
                kernels.roll_into(self._obstacles, self._spare, dx, dy)
                self._obstacles, self._spare = self._spare, self._obstacles
        self._ix0, self._iy0 = ix0, iy0

    def update(self, pose: Pose2D, ranges: npt.ArrayLike, angles: npt.ArrayLike,
               laser_offset: Pose2D = LASER_OFFSET, range_max: float = 30.0
               ) -> Costmap:
        """Roll the window to ``pose`` (world, m/rad), clear and mark with a scan, re-inflate.

        ``ranges`` (m) and ``angles`` (rad, laser frame) are per beam; ``laser_offset`` is the
        laser pose in the robot frame. Returns the new :attr:`costmap`.
        """
        cfg = self.config
        res = cfg.resolution
        self._roll_to(pose)
        assert self._ix0 is not None and self._iy0 is not None
        r = np.ascontiguousarray(ranges, dtype=np.float64)
        a = np.ascontiguousarray(angles, dtype=np.float64)
        lp = pose.compose(laser_offset.x, laser_offset.y, laser_offset.theta)
        ox, oy = self._gx + self._ix0 * res, self._gy + self._iy0 * res
        if r.size >= 2:
            # Clearing by polar look-up of every window cell (see class docstring); only marked
            # cells can change, so only they are looked up (compiled; numpy's float32 hypot and
            # arctan2 in between, as before).
            oyi, oxi, fx, fy = kernels.marked_in_laser_frame(
                self._obstacles, res, ox - lp.x, oy - lp.y, math.cos(lp.theta),
                math.sin(lp.theta))
            rho, phi = np.hypot(fx, fy), np.arctan2(fy, fx)
        else:
            oyi = oxi = np.empty(0, dtype=np.intp)
            rho = phi = np.empty(0, dtype=np.float32)
        # The rest in one compiled call (the same kernels as _clear_footprint and _rebuild):
        # clearing and marking, footprint clearing, the change test, the rebuild.
        force, use_static, s_leth, s_unk, off_x, off_y = self._rebuild_inputs()
        rebuilt, cost, dist, sq = edt_kernels.finish_update(
            self._obstacles, self._built_obstacles, r.size > 0, oyi, oxi, rho, phi, r, a, res,
            cfg.raytrace_range, min(cfg.obstacle_range, range_max - 1e-6), lp.x, lp.y,
            lp.theta, ox, oy, self._k_foot if cfg.footprint_clearing_enabled else -1,
            pose.x, pose.y, math.cos(pose.theta), math.sin(pose.theta), self._edge_array,
            self._area2, force, use_static, s_leth, s_unk, off_x, off_y, self._lethal,
            self._unknown, self._lut)
        if rebuilt:
            self._built_key = (self._ix0, self._iy0)
            self._costmap = Costmap(cost, res, ox, oy, dist, sq)
        return self.costmap

    def _clear_footprint(self, pose: Pose2D, ox: float, oy: float) -> None:
        """Unmark the cells whose centres lie inside the robot's footprint polygon."""
        res = self.config.resolution
        k = self._k_foot
        cx, cy = math.floor((pose.x - ox) / res), math.floor((pose.y - oy) / res)
        x0, x1 = max(cx - k, 0), min(cx + k + 1, self.n)
        y0, y1 = max(cy - k, 0), min(cy + k + 1, self.n)
        if x0 >= x1 or y0 >= y1:
            return
        kernels.clear_footprint(self._obstacles, x0, x1, y0, y1, ox, oy, res, pose.x, pose.y,
                                math.cos(pose.theta), math.sin(pose.theta), self._edge_array,
                                self._area2)

    def _rebuild_inputs(self) -> tuple[bool, bool, BoolArray, BoolArray, int, int]:
        """(force, use_static, static lethal, static unknown, off_x, off_y) of a rebuild at
        the current window position: ``force`` unless the last rebuild was at this
        position (then only a changed obstacle layer rebuilds: the static layer does not
        change); the static masks (0 x 0: none, all off the map) and the window's cell
        (0, 0) in the static map's cells."""
        assert self._ix0 is not None and self._iy0 is not None
        force = self._costmap is None or self._built_key != (self._ix0, self._iy0)
        st = self.static
        if not (self.config.use_static_layer and st is not None):
            return force, False, self._no_mask, self._no_mask, 0, 0
        res = self.config.resolution
        off_x = round((self._gx + self._ix0 * res - st.origin_x) / res)
        off_y = round((self._gy + self._iy0 * res - st.origin_y) / res)
        have = st.lethal_mask is not None and st.unknown_mask is not None
        s_leth = st.lethal_mask if have and st.lethal_mask is not None else self._no_mask
        s_unk = st.unknown_mask if have and st.unknown_mask is not None else self._no_mask
        return force, True, s_leth, s_unk, off_x, off_y

    def _rebuild(self) -> Costmap:
        cfg = self.config
        res = cfg.resolution
        if self._ix0 is None or self._iy0 is None:
            return self.costmap
        # Same window position and obstacle layer as the last rebuild: the result would be
        # identical (the static layer does not change), so keep it.
        key = (self._ix0, self._iy0)
        force, use_static, s_leth, s_unk, off_x, off_y = self._rebuild_inputs()
        changed = kernels.copy_if_changed(self._obstacles, self._built_obstacles)
        if not force and not changed:
            return self.costmap
        self._built_key = key
        lethal, unknown = self._lethal, self._unknown
        if use_static:
            any_l, any_u = kernels.compose_into(self._obstacles, s_leth, s_unk, off_x, off_y,
                                                True, lethal, unknown)
        else:
            any_l, any_u = kernels.compose_into(self._obstacles, self._obstacles,
                                                self._obstacles, 0, 0, False, lethal, unknown)
        # inflate_sq in one compiled pass (the same values)
        cost, dist, sq = edt_kernels.inflate_window_known(lethal, unknown, self._lut, res,
                                                          any_l, any_u)
        self._costmap = Costmap(cost, res, self._gx + self._ix0 * res,
                               self._gy + self._iy0 * res, dist, sq)
        return self._costmap
