"""Loading, locating and checking arenas (a folder with ``scenario.yaml`` + a ROS map).

An :class:`Arena` holds the ``static_map`` (what the robot and the expert know) and the
``world`` (the simulation truth: the static map with the scenario's unmapped obstacles
rasterised as occupied, and unknown cells made occupied when ``unknown_is_solid``).
Every failure is an :class:`ArenaError` (``"<file>: <field>: <reason>"``).
"""

from __future__ import annotations

import itertools
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import ValidationError

from ocu_server.arena.errors import ArenaError
from ocu_server.arena.mapfile import load_map_yaml
from ocu_server.arena.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from ocu_server.arena.scenario import REGION_KINDS, Scenario, Shape
from ocu_server.arena.search import (
    ENV_VAR,
    SCENARIO_FILE,
    ArenaInfo,
    arena_search_dirs,
    list_arenas,
    shipped_arenas_dir,
)
from ocu_server.arena.yamlio import line_of, load_yaml_mapping
from ocu_server.geometry import Pose2D

__all__ = [
    "ENV_VAR",
    "INFLATION_RADIUS_M",
    "ROBOT_RADIUS_M",
    "SCENARIO_FILE",
    "Arena",
    "ArenaError",
    "ArenaInfo",
    "ArenaReport",
    "arena_search_dirs",
    "build_world",
    "check_arena",
    "list_arenas",
    "load_arena",
    "rasterize_shape",
    "route_leg_paths",
    "shipped_arenas_dir",
]

ROBOT_RADIUS_M = 0.25
"""Footprint radius (m) used by the checks (the Pioneer 3-DX body is ~0.45 x 0.42 m)."""
INFLATION_RADIUS_M = 0.55
"""The original costmap inflation radius (m); only used for warnings."""

BoolArray = npt.NDArray[np.bool_]


# -- data ----------------------------------------------------------------------------------
@dataclass(eq=False)
class Arena:
    """A loaded arena. Maps are in the world frame (m); see :class:`OccupancyMap`."""

    name: str
    root: Path
    scenario_path: Path
    scenario: Scenario
    static_map: OccupancyMap
    world: OccupancyMap
    map_path: Path | None = None
    map_warnings: list[str] = field(default_factory=list)
    """What the map loader changed (e.g. a rotated origin resampled); ``arena check`` shows it."""

    @property
    def start(self) -> Pose2D:
        return self.scenario.start.to_pose()

    def waypoint(self, name: str) -> Pose2D:
        """Pose of a named waypoint (KeyError when unknown)."""
        return self.scenario.waypoints[name].to_pose()

    def route_poses(self) -> list[Pose2D]:
        """Start pose then the route's waypoints, in order."""
        return self.scenario.route_poses()


@dataclass
class ArenaReport:
    """Result of :func:`check_arena`: the arena, warnings, errors and a summary."""

    arena: Arena
    warnings: list[str] = field(default_factory=list)
    errors: list[ArenaError] = field(default_factory=list)
    summary: dict[str, Any] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.errors

    def format(self) -> str:
        """Human-readable multi-line text for ``ocu-sim arena check``."""
        s = self.summary
        lines = [f"arena {self.arena.name}: {self.arena.scenario_path}"]
        lines.append(f"  map: {s['map_cells'][0]} x {s['map_cells'][1]} cells, "
                     f"{s['map_size_m'][0]:.2f} x {s['map_size_m'][1]:.2f} m, "
                     f"resolution {s['resolution']:.3f} m, origin "
                     f"({s['origin'][0]:.3f}, {s['origin'][1]:.3f})")
        lines.append(f"  free area: static {s['free_area_m2']:.1f} m^2, "
                     f"world {s['world_free_area_m2']:.1f} m^2")
        st = s["start"]
        lines.append(f"  start: ({st[0]:.2f}, {st[1]:.2f}, {st[2]:.4f})")
        for n, p in s["waypoints"].items():
            lines.append(f"  waypoint {n}: ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.4f})")
        lines.append(f"  route: {' -> '.join(['start', *s['route']])}")
        for leg in s.get("legs", []):
            length = "unreachable" if leg["length_m"] is None else f"{leg['length_m']:.2f} m"
            cross = ", ".join(f"{k} x{v}" for k, v in leg["crossings"].items()) or "no regions"
            fires = ", ".join(f"{k} x{v}" for k, v in leg.get("fires", {}).items()) or "none"
            lines.append(f"    leg {leg['from']} -> {leg['to']}: {length}; crosses {cross}; "
                         f"fires {fires}")
        for r in s["regions"]:
            rule = ""
            if "trigger" in r:
                dur = r.get("duration_s")
                rule = f"; trigger {r['trigger']}" + (
                    "" if r["kind"] != "laser_noise" else
                    ", while inside" if dur is None else f", for <= {dur:g} s")
            lines.append(f"  region {r['name']} ({r['kind']}): bbox "
                         f"[{', '.join(f'{v:.2f}' for v in r['bbox'])}], {r['area_m2']:.2f} m^2"
                         f"{rule}")
        lines.append(f"  obstacles: {s['obstacles']}, victims: {s['victims']}, "
                     f"hazards: {s['hazards']}")
        lines.extend(f"  warning: {w}" for w in self.warnings)
        lines.extend(f"  error: {e}" for e in self.errors)
        lines.append("  OK" if self.ok else f"  FAILED ({len(self.errors)} error(s))")
        return "\n".join(lines)


def _resolve(name_or_path: str | Path) -> Path:
    """The scenario.yaml for an arena name, folder or file."""
    text = str(name_or_path)
    looks_like_path = (isinstance(name_or_path, Path) or os.sep in text or "/" in text
                       or text.endswith((".yaml", ".yml")) or text.startswith("."))
    p = Path(text).expanduser()
    if looks_like_path or p.exists():
        if p.is_dir():
            return p / SCENARIO_FILE
        return p
    for d in arena_search_dirs():
        cand = d / text / SCENARIO_FILE
        if cand.is_file():
            return cand
    known = ", ".join(a.name for a in list_arenas()) or "none"
    raise ArenaError(text, "arena", f"unknown arena name {text!r} (known: {known})")


# -- rasterising ---------------------------------------------------------------------------
def rasterize_shape(occ_map: OccupancyMap, shape: Shape) -> BoolArray:
    """Cells (H x W mask) covered by a shape: every cell a rect overlaps; for a polygon, the
    cells whose centre is inside plus the cells of its vertices (so thin shapes never vanish)."""
    mask = np.zeros(occ_map.data.shape, dtype=bool)
    x0, y0, x1, y1 = shape.bbox
    res = occ_map.resolution
    ix0 = max(math.floor((x0 - occ_map.origin_x) / res), 0)
    iy0 = max(math.floor((y0 - occ_map.origin_y) / res), 0)
    ix1 = min(math.ceil((x1 - occ_map.origin_x) / res), occ_map.width)
    iy1 = min(math.ceil((y1 - occ_map.origin_y) / res), occ_map.height)
    if ix0 >= ix1 or iy0 >= iy1:
        return mask
    if shape.rect is not None:
        mask[iy0:iy1, ix0:ix1] = True
        return mask
    iy, ix = np.mgrid[iy0:iy1, ix0:ix1]
    cx, cy = occ_map.cell_to_world(ix, iy)
    mask[iy0:iy1, ix0:ix1] = shape.contains_points(cx, cy)
    vx, vy = occ_map.world_to_cell(shape.vertices[:, 0], shape.vertices[:, 1])
    ok = occ_map.in_bounds(vx, vy)
    mask[vy[ok], vx[ok]] = True
    return mask


def build_world(static_map: OccupancyMap, scenario: Scenario) -> OccupancyMap:
    """The simulation truth: static map + unmapped obstacles (occupied); unknown -> occupied
    when ``scenario.unknown_is_solid``."""
    world = static_map.copy()
    if scenario.unknown_is_solid:
        world.data[world.data == UNKNOWN] = OCCUPIED
    for ob in scenario.obstacles:
        world.data[rasterize_shape(world, ob)] = OCCUPIED
    return world


def _solid(occ_map: OccupancyMap, unknown_is_solid: bool) -> BoolArray:
    solid = np.asarray(occ_map.data == OCCUPIED)
    if unknown_is_solid:
        solid |= occ_map.data == UNKNOWN
    return solid


def _clearance_field(solid: BoolArray, res: float) -> npt.NDArray[np.float64]:
    """Distance (m) from each cell centre to the nearest solid cell centre (0 on solid)."""
    if not solid.any():
        return np.full(solid.shape, np.inf)
    from scipy import ndimage  # lazy: `ocu-sim arenas` must not pay for scipy's import

    return np.asarray(ndimage.distance_transform_edt(~solid), dtype=np.float64) * res


def _point_clearance(occ_map: OccupancyMap, solid: BoolArray, x: float, y: float,
                     radius: float) -> float:
    """Distance (m) from (x, y) to the nearest solid cell centre within ``radius`` + 1 cell
    (``inf`` when none)."""
    res = occ_map.resolution
    r = radius + res
    lo_x, lo_y = occ_map.world_to_cell(x - r, y - r)
    hi_x, hi_y = occ_map.world_to_cell(x + r, y + r)
    ix0, iy0 = max(int(lo_x), 0), max(int(lo_y), 0)
    ix1, iy1 = min(int(hi_x) + 1, occ_map.width), min(int(hi_y) + 1, occ_map.height)
    if ix0 >= ix1 or iy0 >= iy1:
        return math.inf
    window = solid[iy0:iy1, ix0:ix1]
    if not window.any():
        return math.inf
    iy, ix = np.nonzero(window)
    cx, cy = occ_map.cell_to_world(ix + ix0, iy + iy0)
    return float(np.min(np.hypot(cx - x, cy - y)))


def _component_at(labels: npt.NDArray[np.int32], occ_map: OccupancyMap, x: float,
                  y: float) -> int:
    """Label of the traversable component at (x, y), looking at the 3 x 3 neighbourhood."""
    ix, iy = (int(v) for v in occ_map.world_to_cell(x, y))
    best = 0
    best_d = math.inf
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            jx, jy = ix + dx, iy + dy
            if 0 <= jx < occ_map.width and 0 <= jy < occ_map.height and labels[jy, jx] > 0:
                d = float(dx * dx + dy * dy)
                if d < best_d:
                    best, best_d = int(labels[jy, jx]), d
    return best


# -- pydantic error -> ArenaError -----------------------------------------------------------
def _field_path(loc: Sequence[str | int]) -> tuple[str, list[str | int]]:
    """``('regions', 2, 'laser_noise', 'rect')`` -> ``'regions[2].rect'`` (union tag dropped)."""
    parts: list[str | int] = []
    for i, part in enumerate(loc):
        if (isinstance(part, str) and part in REGION_KINDS and i >= 2
                and isinstance(loc[i - 1], int) and loc[i - 2] == "regions"):
            continue
        if isinstance(part, str) and part.startswith(("function-", "tagged-union")):
            continue
        parts.append(part)
    text = ""
    for part in parts:
        text += f"[{part}]" if isinstance(part, int) else (f".{part}" if text else str(part))
    return text or "scenario", parts


def _reason(err: Any) -> str:
    kind = err.get("type", "")
    msg = str(err.get("msg", "invalid"))
    if kind == "missing":
        return "missing required field"
    if kind == "extra_forbidden":
        return "unknown field (not allowed here)"
    if kind == "union_tag_not_found":
        return f"missing 'kind' (one of {', '.join(REGION_KINDS)})"
    return msg.removeprefix("Value error, ")


def _validation_to_error(path: Path, exc: ValidationError, node: Any) -> ArenaError:
    err = exc.errors()[0]
    field_text, parts = _field_path(err["loc"])
    reason = _reason(err)
    if err.get("type") == "missing":  # point at the mapping that lacks the key, if nested
        line = line_of(node, parts[:-1]) if len(parts) > 1 else None
    else:
        line = line_of(node, parts)
    more = len(exc.errors()) - 1
    if line is not None:
        reason += f" (line {line})"
    if more:
        reason += f" [+{more} more error(s)]"
    return ArenaError(path, field_text, reason)


# -- loading -------------------------------------------------------------------------------
def _load_scenario(path: Path) -> Scenario:
    doc, node = load_yaml_mapping(path)
    try:
        return Scenario.model_validate(doc)
    except ValidationError as exc:
        raise _validation_to_error(path, exc, node) from None


def _geometry_errors(arena: Arena, robot_radius: float) -> list[ArenaError]:
    """Start/waypoint placement and route reachability errors."""
    scn, path = arena.scenario, arena.scenario_path
    errors: list[ArenaError] = [ArenaError(path, f, r) for f, r in scn.reference_errors()]
    static, world = arena.static_map, arena.world
    world_solid = _solid(world, scn.unknown_is_solid)
    poses: list[tuple[str, str, Pose2D]] = [("start", "start", scn.start.to_pose())]
    poses += [(n, f"waypoints.{n}", p.to_pose()) for n, p in scn.waypoints.items()]
    placed_ok: dict[str, bool] = {}
    for label, fld, p in poses:
        v = static.value_at(p.x, p.y)
        ix, iy = static.world_to_cell(p.x, p.y)
        reason = None
        if not bool(static.in_bounds(ix, iy)):
            xmin, ymin, xmax, ymax = static.bounds
            reason = (f"({p.x:.3f}, {p.y:.3f}) is outside the map "
                      f"[{xmin:.3f}, {ymin:.3f}, {xmax:.3f}, {ymax:.3f}]")
        elif v == OCCUPIED:
            reason = f"({p.x:.3f}, {p.y:.3f}) is in an occupied map cell"
        elif v != FREE:
            reason = f"({p.x:.3f}, {p.y:.3f}) is in an unknown map cell"
        else:
            d = _point_clearance(world, world_solid, p.x, p.y, robot_radius)
            if d <= robot_radius:
                reason = (f"robot footprint (radius {robot_radius:.2f} m) at ({p.x:.3f}, "
                          f"{p.y:.3f}) overlaps an obstacle (clearance {d:.3f} m)")
        placed_ok[label] = reason is None
        if reason is not None:
            errors.append(ArenaError(path, fld, reason))
    legs = _legs(scn)
    if not legs:
        return errors
    for which, occ in (("static map", static), ("world", world)):
        solid = _solid(occ, scn.unknown_is_solid)
        traversable = _clearance_field(solid, occ.resolution) > robot_radius
        from scipy import ndimage

        labels, _ = ndimage.label(traversable, structure=np.ones((3, 3), dtype=bool))
        for i, (a, b) in enumerate(legs):
            if not (placed_ok.get(a, False) and placed_ok.get(b, False)):
                continue
            pa, pb = _pose_of(scn, a), _pose_of(scn, b)
            la = _component_at(labels, occ, pa.x, pa.y)
            lb = _component_at(labels, occ, pb.x, pb.y)
            if la == 0 or la != lb:
                extra = "" if which == "static map" else " (blocked by unmapped obstacles)"
                errors.append(ArenaError(
                    path, f"route[{i}]",
                    f"unreachable waypoint {b!r} from {a!r} on the {which} for a robot of "
                    f"radius {robot_radius:.2f} m{extra}"))
        if any("unreachable" in e.reason for e in errors):
            break
    return errors


def _legs(scn: Scenario) -> list[tuple[str, str]]:
    names = ["start", *scn.route]
    return list(itertools.pairwise(names))


def _pose_of(scn: Scenario, name: str) -> Pose2D:
    return scn.start.to_pose() if name == "start" else scn.waypoints[name].to_pose()


def _load_unchecked(name_or_path: str | Path) -> Arena:
    scenario_path = _resolve(name_or_path)
    if not scenario_path.is_file():
        raise ArenaError(scenario_path, "file", "file not found")
    scn = _load_scenario(scenario_path)
    map_path = Path(scn.map).expanduser()
    if not map_path.is_absolute():
        map_path = scenario_path.parent / map_path
    if not map_path.is_file():
        raise ArenaError(scenario_path, "map", f"map file not found: {map_path}")
    map_warnings: list[str] = []
    static = load_map_yaml(map_path, warn=map_warnings.append)
    for w in map_warnings:
        logging.getLogger(__name__).warning("%s: %s", map_path, w)
    world = build_world(static, scn)
    return Arena(scn.name, scenario_path.parent, scenario_path, scn, static, world, map_path,
                 [f"map {map_path.name}: {w}" for w in map_warnings])


def load_arena(name_or_path: str | Path, *, robot_radius: float = ROBOT_RADIUS_M) -> Arena:
    """Load an arena by name (search path: ``$OCU_SIM_ARENAS`` then the shipped ``arenas/``),
    by folder, or by its ``scenario.yaml``; raises :class:`ArenaError` on the first problem."""
    arena = _load_unchecked(name_or_path)
    errors = _geometry_errors(arena, robot_radius)
    if errors:
        raise errors[0]
    return arena


# -- checking ------------------------------------------------------------------------------
def route_leg_paths(arena: Arena, robot_radius: float = ROBOT_RADIUS_M,
                    inflation_radius: float = INFLATION_RADIUS_M
                    ) -> list[tuple[str, str, npt.NDArray[np.float64] | None]]:
    """A navfn-like shortest path per leg on the static map (cells closer than the robot radius
    are forbidden; cost rises linearly inside the inflation radius)."""
    from skimage.graph import MCP_Geometric

    scn, occ = arena.scenario, arena.static_map
    dist = _clearance_field(_solid(occ, scn.unknown_is_solid), occ.resolution)
    span = max(inflation_radius - robot_radius, 1e-6)
    cost = 1.0 + 10.0 * np.clip((inflation_radius - dist) / span, 0.0, 1.0)
    cost[dist <= robot_radius] = np.inf
    out: list[tuple[str, str, npt.NDArray[np.float64] | None]] = []
    for a, b in _legs(scn):
        pa, pb = _pose_of(scn, a), _pose_of(scn, b)
        sa = tuple(int(v) for v in occ.world_to_cell(pa.x, pa.y))[::-1]
        sb = tuple(int(v) for v in occ.world_to_cell(pb.x, pb.y))[::-1]
        c = cost.copy()
        c[sa], c[sb] = 1.0, 1.0  # the checks above already vetted the end poses
        mcp = MCP_Geometric(c, fully_connected=True)
        cum, _ = mcp.find_costs([sa], [sb])
        if not np.isfinite(cum[sb]):
            out.append((a, b, None))
            continue
        cells = np.asarray(mcp.traceback(sb), dtype=np.float64)
        xs, ys = occ.cell_to_world(cells[:, 1], cells[:, 0])
        out.append((a, b, np.column_stack([xs, ys])))
    return out


def _region_rule(r: Any) -> dict[str, Any]:
    """When a region fires (``arena check``): trigger and, for noise, the window (s)."""
    if r.kind == "laser_noise":
        return {"trigger": r.trigger, "duration_s": r.max_duration_s}
    if r.kind == "secondary_task":
        return {"trigger": r.trigger, "on_leg_from": r.on_leg_from}
    return {}


def _leg_fires(scn: Any, legs: list[dict[str, Any]]) -> None:
    """Per leg, how often each noise/task region fires along the shortest paths, by its
    trigger (``legs[i]["fires"]``); legs are in route order from the start."""
    fired_once: set[str] = set()
    for leg in legs:
        fires: dict[str, int] = {}
        for r in scn.regions:
            k = int(leg["crossings"].get(r.name, 0))
            trig = getattr(r, "trigger", None)
            if trig is None or k == 0:
                continue
            if getattr(r, "on_leg_from", None) is not None and leg["from"] != r.on_leg_from:
                continue
            if trig == "each_entry":
                n = k
            elif trig == "each_leg":
                n = 1
            else:
                n = 0 if r.name in fired_once else 1
                fired_once.add(r.name)
            if n:
                fires[r.name] = n
        leg["fires"] = fires


def _entries(inside: BoolArray) -> int:
    """Number of times a boolean sequence switches on."""
    if inside.size == 0:
        return 0
    return int(inside[0]) + int(np.count_nonzero(inside[1:] & ~inside[:-1]))


def check_arena(name_or_path: str | Path, *, robot_radius: float = ROBOT_RADIUS_M,
                inflation_radius: float = INFLATION_RADIUS_M,
                raise_on_error: bool = True) -> ArenaReport:
    """Load and check an arena; returns warnings and a summary (see :meth:`ArenaReport.format`).

    Parse/schema/map failures always raise :class:`ArenaError`; placement and reachability
    errors raise the first one unless ``raise_on_error`` is False (then they are in
    ``report.errors``).
    """
    arena = _load_unchecked(name_or_path)
    scn, occ = arena.scenario, arena.static_map
    report = ArenaReport(arena, errors=_geometry_errors(arena, robot_radius))
    if report.errors and raise_on_error:
        raise report.errors[0]
    cell_area = occ.resolution ** 2
    xmin, ymin, xmax, ymax = occ.bounds
    summary: dict[str, Any] = {
        "name": scn.name,
        "map_cells": (occ.width, occ.height),
        "map_size_m": (occ.width_m, occ.height_m),
        "resolution": occ.resolution,
        "origin": (occ.origin_x, occ.origin_y),
        "free_area_m2": float(np.count_nonzero(occ.free)) * cell_area,
        "occupied_area_m2": float(np.count_nonzero(occ.occupied)) * cell_area,
        "unknown_area_m2": float(np.count_nonzero(occ.unknown)) * cell_area,
        "world_free_area_m2": float(np.count_nonzero(arena.world.free)) * cell_area,
        "start": scn.start.to_pose().as_tuple(),
        "waypoints": {n: p.to_pose().as_tuple() for n, p in scn.waypoints.items()},
        "route": list(scn.route),
        "regions": [{"name": r.name, "kind": r.kind, "bbox": r.bbox, "area_m2": r.area,
                     **_region_rule(r)} for r in scn.regions],
        "obstacles": len(scn.obstacles),
        "victims": len(scn.victims),
        "hazards": len(scn.hazards),
    }
    warn = report.warnings
    warn.extend(arena.map_warnings)
    for i, r in enumerate(scn.regions):
        bx0, by0, bx1, by1 = r.bbox
        if bx1 < xmin or bx0 > xmax or by1 < ymin or by0 > ymax:
            warn.append(f"regions[{i}] {r.name!r} lies entirely outside the map")
    for i, o in enumerate(scn.obstacles):
        if not rasterize_shape(occ, o).any():
            warn.append(f"obstacles[{i}] {o.name!r} lies entirely outside the map")
    markers = [("victims", i, v.x, v.y) for i, v in enumerate(scn.victims)]
    markers += [("hazards", i, h.x, h.y) for i, h in enumerate(scn.hazards)]
    for label, i, mx, my in markers:
        if not bool(occ.in_bounds(*occ.world_to_cell(mx, my))):
            warn.append(f"{label}[{i}] at ({mx:.2f}, {my:.2f}) is outside the map")
    if not report.errors:
        solid = _solid(occ, scn.unknown_is_solid)
        for n, p in [("start", scn.start), *scn.waypoints.items()]:
            d = _point_clearance(occ, solid, p.x, p.y, inflation_radius)
            if d < inflation_radius:
                warn.append(f"{n} is within the {inflation_radius:.2f} m inflation radius of "
                            f"a wall (clearance {d:.2f} m): reachable, at a higher path cost")
        legs = []
        for a, b, pts in route_leg_paths(arena, robot_radius, inflation_radius):
            entry: dict[str, Any] = {"from": a, "to": b, "length_m": None, "crossings": {}}
            if pts is not None:
                seg = np.diff(pts, axis=0)
                entry["length_m"] = float(np.hypot(seg[:, 0], seg[:, 1]).sum())
                for r in scn.regions:
                    k = _entries(r.contains_points(pts[:, 0], pts[:, 1]))
                    if k:
                        entry["crossings"][r.name] = k
            legs.append(entry)
        _leg_fires(scn, legs)
        summary["legs"] = legs
        crossed = {name for leg in legs for name in leg["crossings"]}
        for r in scn.regions:
            if r.name not in crossed:
                warn.append(f"region {r.name!r} is not crossed by any leg's shortest path")
    report.summary = summary
    return report
