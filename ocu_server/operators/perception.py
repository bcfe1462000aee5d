"""What a simulated person knows of the world: the static map plus the unmapped obstacles they
have seen, and shortest paths on that private map.

A person sees obstacles in the camera; the simulation has no image, so the laser scan stands in
for it: scan points inside the camera's view (range and half-angle) that fall on cells which are
free in the static map, and away from mapped walls, are counted per cell; once a cell has been
seen on ``confirm_scans`` scans it is marked occupied in a *private copy* of the static map and
the person's planner is rebuilt on it. Scans taken while the laser is degraded (noise region)
are ignored: the camera image is not degraded by laser noise.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.ndimage import distance_transform_edt

from ocu_server.arena.occupancy import OCCUPIED, OccupancyMap
from ocu_server.nav.costmap import StaticCostmap
from ocu_server.nav.global_planner import GlobalPlanner
from ocu_server.operators import kernels
from ocu_server.sim import libm
from ocu_server.trial.types import ScanSnapshot

F64Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

_WALL_MARGIN_M = 0.15  # points this close to a mapped wall are the wall, not a new obstacle


class PrivateMap:
    """The static map plus the unmapped obstacles this person has noticed (world frame, m)."""

    def __init__(self, static_map: OccupancyMap, view_range_m: float, view_half_angle: float,
                 confirm_scans: int) -> None:
        self.static_map = static_map
        self.map = OccupancyMap(static_map.data.copy(), static_map.resolution,
                                static_map.origin_x, static_map.origin_y)
        self.view_range_m = view_range_m
        self.view_half_angle = view_half_angle
        self.confirm_scans = confirm_scans
        free = static_map.data == 0
        # distance (m) of each free cell to the nearest non-free cell of the static map
        self._clearance = distance_transform_edt(free) * static_map.resolution
        self.clearance: F64Array = np.ascontiguousarray(self._clearance)
        """Distance (m) of each cell to the nearest non-free cell of the static map."""
        self.wall_margin = _WALL_MARGIN_M
        self._hits = np.zeros(static_map.data.shape, dtype=np.int16)
        self._last_scan_t = -math.inf
        self.marked_cells = 0
        self._beam_cache: tuple[tuple[float, float, int], F64Array,
                                npt.NDArray[np.bool_]] | None = None
        self._compiled_trig = libm.compiled_trig_is_numpy()

    def observe(self, scan: ScanSnapshot | None, degraded: bool) -> bool:
        """Look at a scan; True if new obstacle cells were marked (re-plan)."""
        if scan is None or scan.t <= self._last_scan_t:
            return False
        self._last_scan_t = scan.t
        if degraded:
            return False
        r = scan.ranges
        angles, in_view = self._beams(scan.angle_min, scan.angle_increment, r.shape[0])
        r_limit = min(self.view_range_m, scan.range_max - 1e-6)
        lp = scan.laser_pose
        sm = self.static_map
        # compiled: the cells of the points on the map away from walls (``_new_cells_numpy``)
        if self._compiled_trig:  # the same beams, angles and bits, cos / sin compiled too
            codes = kernels.new_obstacle_cells_trig(
                np.ascontiguousarray(r), angles, in_view, r_limit, lp.theta, lp.x, lp.y,
                self.clearance, sm.origin_x, sm.origin_y, sm.resolution, _WALL_MARGIN_M)
        else:
            keep = (r < r_limit) & in_view
            if not keep.any():
                return False
            a = lp.theta + angles[keep]
            codes = kernels.new_obstacle_cells(r[keep], np.cos(a), np.sin(a), lp.x, lp.y,
                                               self.clearance, sm.origin_x, sm.origin_y,
                                               sm.resolution, _WALL_MARGIN_M)
        if codes.shape[0] == 0:
            return False
        flat = np.unique(codes)
        hits = self._hits.reshape(-1)
        hits[flat] += 1
        seen = flat[hits[flat] >= self.confirm_scans]
        data = self.map.data.reshape(-1)
        fresh = seen[data[seen] != OCCUPIED]
        if fresh.size == 0:
            return False
        data[fresh] = OCCUPIED
        self.marked_cells += int(fresh.size)
        return True

    def _new_cells_numpy(self, r: F64Array, a: F64Array, lx: float, ly: float) -> IntArray:
        """The numpy reference of :func:`kernels.new_obstacle_cells` (then ``np.unique``): the
        cells of the points at ranges ``r``, world angles ``a`` from (lx, ly), on the map and
        away from its walls."""
        x = lx + r * np.cos(a)
        y = ly + r * np.sin(a)
        ix, iy = self.static_map.world_to_cell(x, y)
        ok = self.static_map.in_bounds(ix, iy)
        ix, iy = ix[ok], iy[ok]
        new = self._clearance[iy, ix] > _WALL_MARGIN_M
        flat: IntArray = np.unique(iy[new] * self.static_map.width + ix[new])
        return flat

    def _beams(self, angle_min: float, increment: float, n: int
               ) -> tuple[F64Array, npt.NDArray[np.bool_]]:
        """Beam angles (rad, laser frame) and which are inside the camera's view; the same
        for every scan of a laser, so computed once per (angle_min, increment, n)."""
        key = (angle_min, increment, n)
        cached = self._beam_cache
        if cached is None or cached[0] != key:
            angles: F64Array = angle_min + increment * np.arange(n, dtype=np.float64)
            in_view: npt.NDArray[np.bool_] = np.abs(angles) <= self.view_half_angle
            cached = self._beam_cache = (key, angles, in_view)
        return cached[1], cached[2]

    def unmapped(self, x: F64Array, y: F64Array) -> npt.NDArray[np.bool_]:
        """Which world points (m) are not explained by the static map (free there, away from
        mapped walls): things the person sees that the map does not show."""
        ix, iy = self.static_map.world_to_cell(x, y)
        ok = self.static_map.in_bounds(ix, iy)
        out = np.zeros(np.shape(x), dtype=bool)
        out[ok] = self._clearance[iy[ok], ix[ok]] > _WALL_MARGIN_M
        return out


class Planners:
    """Shortest safe paths on a (private) map, one cost-to-go field per purpose (e.g. the
    route goal and a detour point) so alternating between them does not recompute fields."""

    def __init__(self, world_map: OccupancyMap) -> None:
        self.rebuild(world_map)

    def rebuild(self, world_map: OccupancyMap) -> None:
        """Rebuild the costmap (after new obstacles were marked); fields are recomputed lazily."""
        self.costmap = StaticCostmap.from_map(world_map)
        self._planners: dict[str, tuple[tuple[float, float] | None, GlobalPlanner, bool]] = {}

    def plan(self, purpose: str, x0: float, y0: float, x1: float, y1: float) -> F64Array | None:
        """Path (N, 2) from (x0, y0) to (x1, y1) (m), or None if there is none."""
        entry = self._planners.get(purpose)
        if entry is None:
            entry = (None, GlobalPlanner(self.costmap), False)
        goal, planner, ok = entry
        if goal != (x1, y1):
            ok = planner.set_goal(x1, y1)
            goal = (x1, y1)
        self._planners[purpose] = (goal, planner, ok)
        return planner.plan(x0, y0) if ok else None

    def clearance_at(self, x: F64Array, y: F64Array) -> F64Array:
        """Distance (m) from world points to the nearest obstacle of the map; 0 off the map."""
        dist = self.costmap.distance
        if dist is None:
            return np.full(np.shape(x), np.inf)
        ix, iy = self.costmap.world_to_cell(x, y)
        h, w = self.costmap.height, self.costmap.width
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.zeros(ix.shape)
        out[ok] = dist[iy[ok], ix[ok]]
        return out

    def cost_at(self, x: F64Array, y: F64Array) -> npt.NDArray[np.uint8]:
        """Costmap cost (0..255) at world points; 255 off the map."""
        ix, iy = self.costmap.world_to_cell(x, y)
        h, w = self.costmap.height, self.costmap.width
        ok = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.full(ix.shape, 255, dtype=np.uint8)
        out[ok] = self.costmap.data[iy[ok], ix[ok]]
        return out


def path_length(path: F64Array | None) -> float:
    """Length (m) of a polyline, inf for no path."""
    if path is None or len(path) == 0:
        return math.inf
    return float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0
