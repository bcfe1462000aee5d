#!/usr/bin/env python3
"""Generate the shipped arenas (``arenas/<name>/map.yaml``, ``map.pgm``, ``scenario.yaml``).

Deterministic: walls are line segments with a thickness and boxes are axis-aligned rectangles,
rasterised on a 0.025 m grid (a cell is occupied when its centre lies within half the thickness
of a segment, or inside a box). Free space is what a SLAM map would show: the cells 4-connected
to the robot start; every other non-wall cell (outside the outer walls) is unknown.

Usage: ``python scripts/gen_arenas.py [--out arenas] [--render DIR] [--only NAME ...]``.
``--render`` writes ``DIR/<name>_check.png`` (map, regions, obstacles, waypoints, route paths).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from ocu_server.arena.loader import check_arena, load_arena, route_leg_paths  # noqa: E402
from ocu_server.arena.mapfile import save_map_yaml  # noqa: E402
from ocu_server.arena.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap  # noqa: E402

RES = 0.025
MARGIN = 0.5
Seg = tuple[float, float, float, float]
Rect = tuple[float, float, float, float]


# -- rasterising ---------------------------------------------------------------------------
@dataclass
class Canvas:
    """A wall mask on a grid whose lower-left corner is (ox, oy) (m)."""

    ox: float
    oy: float
    width: int
    height: int
    walls: npt.NDArray[np.bool_] = field(init=False)

    def __post_init__(self) -> None:
        self.walls = np.zeros((self.height, self.width), dtype=bool)

    @classmethod
    def around(cls, xmin: float, ymin: float, xmax: float, ymax: float) -> Canvas:
        """A canvas covering the extent plus MARGIN, origin snapped to the grid."""
        ox = math.floor(round((xmin - MARGIN) / RES, 6)) * RES
        oy = math.floor(round((ymin - MARGIN) / RES, 6)) * RES
        w = math.ceil(round((xmax + MARGIN - ox) / RES, 6))
        h = math.ceil(round((ymax + MARGIN - oy) / RES, 6))
        return cls(round(ox, 6), round(oy, 6), w, h)

    def centres(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        xs = self.ox + (np.arange(self.width, dtype=np.float64) + 0.5) * RES
        ys = self.oy + (np.arange(self.height, dtype=np.float64) + 0.5) * RES
        return xs, ys

    def segment(self, x1: float, y1: float, x2: float, y2: float, thickness: float) -> None:
        """Cells whose centre is within thickness/2 of the segment (a capsule)."""
        xs, ys = self.centres()
        px, py = np.meshgrid(xs, ys)
        dx, dy = x2 - x1, y2 - y1
        ll = dx * dx + dy * dy
        t = np.clip(((px - x1) * dx + (py - y1) * dy) / ll, 0.0, 1.0) if ll > 0 else 0.0
        d = np.hypot(px - (x1 + t * dx), py - (y1 + t * dy))
        self.walls |= d <= thickness / 2 + 1e-9

    def box(self, xmin: float, ymin: float, xmax: float, ymax: float) -> None:
        """Cells whose centre is inside the rectangle."""
        xs, ys = self.centres()
        bx = (xs >= xmin) & (xs <= xmax)
        by = (ys >= ymin) & (ys <= ymax)
        self.walls |= by[:, None] & bx[None, :]

    def to_map(self, seed: tuple[float, float]) -> OccupancyMap:
        """Walls occupied, the region 4-connected to ``seed`` free, the rest unknown."""
        labels, _ = ndimage.label(~self.walls)
        ix = int((seed[0] - self.ox) / RES)
        iy = int((seed[1] - self.oy) / RES)
        lab = labels[iy, ix]
        assert lab > 0, "seed inside a wall"
        free = labels == lab
        if free[0, :].any() or free[-1, :].any() or free[:, 0].any() or free[:, -1].any():
            raise SystemExit("the free space leaks to the map border: walls are not closed")
        data = np.full(self.walls.shape, UNKNOWN, dtype=np.int8)
        data[free] = FREE
        data[self.walls] = OCCUPIED
        return OccupancyMap(data, RES, self.ox, self.oy)


# -- arenas ---------------------------------------------------------------------------------
def pose(x: float, y: float, theta: float = 0.0) -> dict[str, float]:
    return {"x": round(x, 4), "y": round(y, 4), "theta": round(theta, 4)}


def rect(x0: float, y0: float, x1: float, y1: float) -> list[float]:
    return [round(x0, 3), round(y0, 3), round(x1, 3), round(y1, 3)]


SIM_MAZE_WALLS: list[Seg] = [  # ARENA_SIM_MAZE.md, (x1, y1, x2, y2) in m
    (-0.35, -2.27, 0.69, -2.27), (4.52, 2.85, 4.52, 6.16), (-4.47, -3.52, 3.73, -3.52),
    (-4.46, -0.33, 3.62, -0.33), (-4.46, -6.27, -4.46, 7.23), (-3.37, 6.15, -3.37, 7.19),
    (-4.48, -6.26, -3.34, -6.26), (-3.38, 6.15, 4.52, 6.15), (-3.51, -1.83, 4.52, -1.83),
    (-4.46, 5.20, 3.59, 5.20), (-3.34, -5.91, 4.51, -5.91), (3.74, -4.90, 3.74, -3.50),
    (-3.01, -4.92, -3.01, -3.52), (-1.32, 2.85, -1.32, 4.25), (-0.29, -0.31, -0.29, 0.34),
    (-3.51, -2.07, -3.51, -1.82), (2.00, -5.90, 2.00, -4.50), (0.40, -4.92, 0.40, -3.52),
    (-3.58, 2.50, -3.58, 2.85), (-0.35, -2.26, -0.35, -1.82), (-1.80, 2.34, -1.80, 2.84),
    (-3.59, 2.84, 6.22, 2.84), (3.16, 1.77, 3.16, 2.84), (1.36, -1.27, 1.71, -1.27),
    (-1.51, -1.26, -0.96, -1.81), (3.60, 3.81, 3.60, 5.21), (2.18, -0.31, 2.18, 0.19),
    (1.72, -1.27, 1.17, -1.82), (3.62, -0.33, 3.07, -0.88), (-0.88, -0.32, -0.33, -0.87),
    (4.25, 1.77, 6.25, 1.77), (-3.03, -1.81, -3.03, -1.21), (-0.35, -3.51, -0.35, -3.07),
    (0.69, -2.26, 0.69, -1.82), (0.69, -3.51, 0.69, -3.07), (3.16, 1.77, 3.51, 1.77),
    (-0.35, -3.07, 0.68, -3.07), (-3.01, 3.81, -3.01, 5.21), (-1.32, -5.90, -1.32, -4.50),
    (4.52, -5.99, 4.52, 1.77), (6.23, 1.77, 6.23, 2.84), (2.00, 2.85, 2.00, 4.25),
    (0.40, 3.81, 0.40, 5.21), (-3.33, -6.25, -3.33, -5.90), (-4.49, 7.19, -3.35, 7.19),
]
SIM_MAZE_BOXES: list[Rect] = [
    (-0.86, 1.81, -0.35, 2.55), (2.63, -0.00, 3.25, 0.96), (-3.53, 1.52, -3.27, 2.16),
    (2.63, -2.75, 2.83, -2.55), (-2.89, 2.24, -2.66, 2.64), (-2.64, 0.30, -2.44, 0.90),
    (0.40, 0.78, 1.30, 1.03), (1.71, 2.24, 1.94, 2.64), (-1.79, 1.15, -1.25, 2.08),
    (-1.92, -2.76, -1.72, -2.56),
]


@dataclass
class ArenaSpec:
    name: str
    static_map: OccupancyMap
    scenario: dict[str, Any]
    # (region name, leg index) -> expected number of crossings of the leg's shortest path
    expect_crossings: dict[tuple[str, int], int] = field(default_factory=dict)


def sim_maze() -> ArenaSpec:
    c = Canvas.around(-4.49, -6.27, 6.25, 7.23)
    for s in SIM_MAZE_WALLS:
        c.segment(*s, thickness=0.08)
    for b in SIM_MAZE_BOXES:
        c.box(*b)
    m = c.to_map(seed=(-3.90, 6.50))
    scenario: dict[str, Any] = {
        "name": "sim_maze",
        "description": ("The maze-like simulated arena of the EMICS study (experiment 1), "
                        "10.74 x 13.50 m: drive A -> B -> A; each leg crosses one laser-noise "
                        "region and, apart from it, one secondary-task region."),
        "map": "map.yaml",
        "start": pose(-3.90, 6.50, math.pi / 2),
        "waypoints": {
            "A": pose(-3.90, 6.75, math.pi / 2),   # top-left alcove (sign at (-3.89, 7.17))
            "B": pose(-3.90, -5.85, -math.pi / 2),  # bottom-left alcove (sign at (-3.89, -6.24))
        },
        "route": ["A", "B", "A"],
        # Extra candidate goals for intent recognition (BOIR): places an operator might head
        # for instead of the route's next waypoint (the east side room, the central hall).
        "intent_goals": {"east_room": pose(5.0, 2.35), "hall": pose(0.5, 0.0)},
        "regions": [
            # Both span the full corridor cross-section, so every path through it crosses them.
            # The 2017 experiment: noise on both legs, at most 30 s after entering (re-armed
            # per leg); the task once per leg.
            {"name": "laser_noise", "kind": "laser_noise", "rect": SIM_MAZE_NOISE,
             "sigma_factor": 0.2, "trigger": "each_leg", "max_duration_s": 30.0},
            {"name": "secondary_task", "kind": "secondary_task", "rect": SIM_MAZE_TASK,
             "task": "mental_rotation", "trigger": "each_leg"},
        ],
        "unknown_is_solid": True,
        "training": False,
    }
    exp = {(n, leg): 1 for n in ("laser_noise", "secondary_task") for leg in (1, 2)}
    exp.update({("laser_noise", 0): 0, ("secondary_task", 0): 0})
    return ArenaSpec("sim_maze", m, scenario, exp)


# Region rectangles of sim_maze (m), placed on the A -> B shortest path: the noise spans the
# upper serpentine between the hanging wall x = -3.01 and the standing wall x = -1.32; the task
# spans the corridor y in [-3.52, -1.83] left of the two small closed rooms. Each covers the whole
# corridor cross-section, so any path through that corridor (both legs) crosses it exactly once.
SIM_MAZE_NOISE = rect(-2.95, 2.88, -1.38, 5.16)
SIM_MAZE_TASK = rect(-1.65, -3.48, -0.40, -1.87)


def wall_with_doors(c: Canvas, p0: tuple[float, float], p1: tuple[float, float],
                    doors: Sequence[tuple[float, float]], t: float) -> None:
    """An axis-aligned wall from p0 to p1 with door openings given as clear intervals (m) along
    it; the capsule ends of the pieces stop exactly at the clear opening."""
    horizontal = p0[1] == p1[1]
    lo, hi = (p0[0], p1[0]) if horizontal else (p0[1], p1[1])
    cuts = [lo]
    for a, b in sorted(doors):
        cuts += [a - t / 2, b + t / 2]
    cuts.append(hi)
    for s, e in zip(cuts[0::2], cuts[1::2], strict=True):
        if horizontal:
            c.segment(s, p0[1], e, p0[1], t)
        else:
            c.segment(p0[0], s, p0[0], e, t)


USAR_T = 0.10  # office wall thickness (m)
# Layout (wall centre lines, m): corridor x 0..10, y 0..1.8 with the open space beyond its end;
# office 1 x 0..4.5 and office 2 x 4.5..9 above the corridor (y 1.8..5.8); open space x 10..16.9,
# y 0..8.0, entered from the corridor end (1.7 m clear).
USAR_DOOR1 = (1.60, 2.55)   # clear opening in the wall y = 1.8 (0.95 m)
USAR_DOOR2 = (6.20, 7.15)   # clear opening in the wall y = 1.8 (0.95 m)
USAR_BOX = (2.30, 1.85, 2.80, 2.35)  # unmapped box: office 1 door clear 1.60 .. 2.30 = 0.70 m
USAR_OPEN_H = 8.0
USAR_OPEN_X1 = 16.9


def usar_office() -> ArenaSpec:
    t, h, x1 = USAR_T, USAR_OPEN_H, USAR_OPEN_X1
    c = Canvas.around(0.0, 0.0, x1, h)
    c.segment(0.0, 0.0, x1, 0.0, t)                           # south wall (corridor + open)
    c.segment(0.0, 0.0, 0.0, 5.8, t)                            # west wall
    c.segment(0.0, 5.8, 9.0, 5.8, t)                            # offices north wall
    c.segment(4.5, 1.8, 4.5, 5.8, t)                            # office 1 | office 2
    c.segment(9.0, 1.8, 9.0, 5.8, t)                            # office 2 east wall
    wall_with_doors(c, (0.0, 1.8), (10.0, 1.8), [USAR_DOOR1, USAR_DOOR2], t)
    c.segment(10.0, 1.8, 10.0, h, t)                            # open space west wall
    c.segment(10.0, h, x1, h, t)                              # open space north wall
    c.segment(x1, 0.0, x1, h, t)                            # open space east wall
    c.box(0.05, 4.6, 1.2, 5.75)     # office 1: desk in the north-west corner
    c.box(7.9, 4.9, 8.95, 5.75)     # office 2: cupboard in the north-east corner
    c.box(11.2, 6.2, 12.6, 7.0)     # open space: table
    c.box(15.7, 0.6, 16.3, 2.4)     # open space: shelf
    m = c.to_map(seed=(0.8, 0.9))
    b, cc, d = (2.25, 3.8), (6.75, 3.8), (13.4, 4.0)
    task_b = rect(1.30, 1.87, 3.00, 2.70)     # inside office 1, behind its door
    task_c = rect(5.90, 1.87, 7.50, 2.70)     # inside office 2, behind its door
    task_d = rect(9.10, 0.05, 9.95, 1.75)     # corridor end, leaving the open space
    scenario: dict[str, Any] = {
        "name": "usar_office",
        "description": ("Search-and-rescue office floor (experiment 2 style): corridor, two "
                        "offices and an open space. Drive A -> B -> C -> D -> A; at B, C, D stop "
                        "at the room centre and identify the victim and the hazard sign; a box not "
                        "in the map narrows the office 1 door; weak WiFi in office 2."),
        "map": "map.yaml",
        "start": pose(0.8, 0.9, 0.0),
        "waypoints": {
            "A": pose(0.8, 0.9, 0.0),               # corridor start
            "B": pose(*b, math.pi / 2),             # office 1 centre
            "C": pose(*cc, math.pi / 2),            # office 2 centre
            "D": pose(*d, 0.0),                     # open space centre
        },
        "route": ["A", "B", "C", "D", "A"],
        "regions": [
            # natural noise near shiny surfaces: there whenever the robot is (experiment 2)
            {"name": "shiny_corridor", "kind": "laser_noise", "rect": rect(3.4, 0.05, 5.6, 1.75),
             "sigma_factor": 0.2, "trigger": "each_entry", "max_duration_s": None},
            {"name": "office2_wifi", "kind": "weak_comms", "rect": rect(4.55, 1.85, 8.95, 5.75),
             "latency_ms": 400.0, "jitter_ms": 100.0, "drop_rate": 0.05},
            {"name": "floor_plan_B", "kind": "secondary_task", "rect": task_b,
             "task": "floor_plan", "on_leg_from": "B", "trigger": "each_leg"},
            {"name": "floor_plan_C", "kind": "secondary_task", "rect": task_c,
             "task": "floor_plan", "on_leg_from": "C", "trigger": "each_leg"},
            {"name": "floor_plan_D", "kind": "secondary_task", "rect": task_d,
             "task": "floor_plan", "on_leg_from": "D", "trigger": "each_leg"},
        ],
        "obstacles": [{"name": "door_box", "rect": rect(*USAR_BOX)}],
        "victims": [
            {"name": "victim_B", "x": 3.9, "y": 5.3, "status": "alive", "area": "B"},
            {"name": "victim_C", "x": 5.2, "y": 5.2, "status": "dead", "area": "C"},
            {"name": "victim_D", "x": 16.2, "y": 7.3, "status": "alive", "area": "D"},
        ],
        "hazards": [
            {"name": "hazard_B", "x": 0.15, "y": 3.2, "kind": "radiation", "area": "B"},
            {"name": "hazard_C", "x": 8.85, "y": 3.4, "kind": "biohazard", "area": "C"},
            {"name": "hazard_D", "x": 10.15, "y": 4.6, "kind": "flammable", "area": "D"},
        ],
        "unknown_is_solid": True,
        "training": False,
    }
    # legs: 0 start->A, 1 A->B, 2 B->C, 3 C->D, 4 D->A
    exp = {("floor_plan_B", 2): 1, ("floor_plan_C", 3): 1, ("floor_plan_D", 4): 1,
           ("shiny_corridor", 1): 0, ("shiny_corridor", 2): 1, ("shiny_corridor", 3): 0,
           ("shiny_corridor", 4): 1, ("office2_wifi", 2): 1, ("office2_wifi", 3): 1}
    return ArenaSpec("usar_office", m, scenario, exp)


TRAINING_T = 0.08
TRAINING_BOXES: list[Rect] = [  # a slalom of four 0.5 m boxes, alternately on each side
    (0.04, 1.55, 1.60, 2.05), (1.65, 3.00, 3.21, 3.50),
    (0.04, 4.45, 1.60, 4.95), (1.65, 5.85, 3.21, 6.35),
]


def training() -> ArenaSpec:
    w, h, t = 3.25, 7.58, TRAINING_T
    c = Canvas.around(0.0, 0.0, w, h)
    for s in ((0.0, 0.0, w, 0.0), (w, 0.0, w, h), (w, h, 0.0, h), (0.0, h, 0.0, 0.0)):
        c.segment(*s, thickness=t)
    for bx in TRAINING_BOXES:
        c.box(*bx)
    m = c.to_map(seed=(0.8, 0.6))
    scenario: dict[str, Any] = {
        "name": "training",
        "description": ("Practice course, 3.25 x 7.58 m, four boxes as a slalom: drive A -> B; "
                        "one laser-noise and one secondary-task region to get to know both."),
        "map": "map.yaml",
        "start": pose(0.8, 0.6, math.pi / 2),
        "waypoints": {"A": pose(0.8, 0.6, math.pi / 2), "B": pose(2.4, 7.0, math.pi / 2)},
        "route": ["A", "B"],
        "regions": [
            {"name": "laser_noise", "kind": "laser_noise", "rect": rect(0.04, 2.10, 3.21, 2.95),
             "sigma_factor": 0.2, "trigger": "each_leg", "max_duration_s": 30.0},
            {"name": "secondary_task", "kind": "secondary_task",
             "rect": rect(0.04, 5.00, 3.21, 5.80), "task": "mental_rotation",
             "trigger": "each_leg"},
        ],
        "unknown_is_solid": True,
        "training": True,
    }
    exp = {("laser_noise", 1): 1, ("secondary_task", 1): 1}
    return ArenaSpec("training", m, scenario, exp)


def check_visibility(spec: ArenaSpec, d: Path) -> None:
    """Every victim/hazard with an ``area`` naming a waypoint is in line of sight of it."""
    arena = load_arena(d)
    occ = arena.world.occupied
    scn = arena.scenario
    items = [(v.name, v.area, v.x, v.y) for v in scn.victims]
    items += [(h.name, h.area, h.x, h.y) for h in scn.hazards]
    for name, area, x, y in items:
        if area is None or area not in scn.waypoints:
            continue
        p = scn.waypoints[area]
        dist = math.hypot(x - p.x, y - p.y)
        s = np.linspace(0.0, max(dist - 0.12, 0.0), max(int(dist / 0.01), 2))
        ix, iy = arena.world.world_to_cell(p.x + (x - p.x) * s / dist, p.y + (y - p.y) * s / dist)
        if occ[iy, ix].any():
            raise SystemExit(f"{spec.name}: {name} not visible from {area}")


def _write_yaml(path: Path, doc: dict[str, Any]) -> None:
    class Dumper(yaml.SafeDumper):
        pass

    def _list(d: yaml.SafeDumper, v: list[Any]) -> yaml.Node:
        flow = all(not isinstance(e, dict | list) for e in v) or all(
            isinstance(e, list) for e in v)
        return d.represent_sequence("tag:yaml.org,2002:seq", v, flow_style=flow)

    def _dict(d: yaml.SafeDumper, v: dict[str, Any]) -> yaml.Node:
        flow = all(isinstance(e, int | float) and not isinstance(e, bool) for e in v.values())
        return d.represent_mapping("tag:yaml.org,2002:map", v, flow_style=flow)

    Dumper.add_representer(list, _list)
    Dumper.add_representer(dict, _dict)
    text = yaml.dump(doc, Dumper=Dumper, sort_keys=False, width=100, allow_unicode=True)
    path.write_text(f"# Generated by scripts/gen_arenas.py; edit the script, not this file.\n"
                    f"{text}", encoding="utf-8")


def write_arena(spec: ArenaSpec, out: Path) -> Path:
    d = out / spec.name
    d.mkdir(parents=True, exist_ok=True)
    save_map_yaml(spec.static_map, d, "map")
    _write_yaml(d / "scenario.yaml", spec.scenario)
    return d


def verify(spec: ArenaSpec, d: Path) -> dict[str, Any]:
    report = check_arena(d)
    for (region, leg), n in spec.expect_crossings.items():
        got = report.summary["legs"][leg]["crossings"].get(region, 0)
        if got != n:
            raise SystemExit(f"{spec.name}: leg {leg} crosses {region} {got} times, expected {n}")
    print(report.format())
    return report.summary


def render(d: Path, png: Path, scale: int = 2) -> None:
    """Map + regions (noise red, task blue, comms green) + obstacles + route paths."""
    from PIL import Image, ImageDraw

    arena = load_arena(d)
    m, scn = arena.world, arena.scenario
    img = Image.fromarray(m.to_image()).convert("RGB")
    img = img.resize((m.width * scale, m.height * scale), Image.Resampling.NEAREST)
    draw = ImageDraw.Draw(img, "RGBA")

    def px(x: float, y: float) -> tuple[float, float]:
        return ((x - m.origin_x) / m.resolution * scale,
                (m.height - (y - m.origin_y) / m.resolution) * scale)

    colours = {"laser_noise": (255, 0, 0, 70), "secondary_task": (0, 0, 255, 70),
               "weak_comms": (0, 170, 0, 60)}
    for r in scn.regions:
        draw.polygon([px(float(x), float(y)) for x, y in r.vertices], fill=colours[r.kind],
                     outline=colours[r.kind][:3])
    ys, xs = np.nonzero(arena.world.occupied & arena.static_map.free)
    for ix, iy in zip(xs.tolist(), ys.tolist(), strict=True):
        row = m.height - 1 - iy
        draw.rectangle([ix * scale, row * scale, ix * scale + scale - 1, row * scale + scale - 1],
                       fill=(255, 140, 0, 255))
    for _a, _b, pts in route_leg_paths(arena):
        if pts is not None:
            draw.line([px(float(x), float(y)) for x, y in pts[::4]], fill=(200, 0, 200, 200),
                      width=2)
    for name, p in [("start", scn.start), *scn.waypoints.items()]:
        cx, cy = px(p.x, p.y)
        rr = 0.25 / m.resolution * scale
        draw.ellipse([cx - rr, cy - rr, cx + rr, cy + rr], outline=(0, 120, 0), width=2)
        hx, hy = px(p.x + 0.35 * math.cos(p.theta), p.y + 0.35 * math.sin(p.theta))
        draw.line([cx, cy, hx, hy], fill=(0, 120, 0), width=2)
        draw.text((cx + rr + 2, cy - 6), name, fill=(0, 90, 0))
    for v in scn.victims:
        cx, cy = px(v.x, v.y)
        draw.text((cx - 3, cy - 6), "x" + ("A" if v.status == "alive" else "D"), fill=(200, 0, 0))
    for h in scn.hazards:
        cx, cy = px(h.x, h.y)
        draw.text((cx - 3, cy - 6), "o" + h.kind[0].upper(), fill=(160, 0, 160))
    img.save(png)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--out", type=Path, default=ROOT / "arenas")
    ap.add_argument("--render", type=Path, default=None)
    ap.add_argument("--only", nargs="*", default=None)
    args = ap.parse_args(argv)
    for build in BUILDERS:
        spec = build()
        if args.only and spec.name not in args.only:
            continue
        d = write_arena(spec, args.out)
        verify(spec, d)
        check_visibility(spec, d)
        if args.render is not None:
            args.render.mkdir(parents=True, exist_ok=True)
            render(d, args.render / f"{spec.name}_check.png")
    return 0


BUILDERS = [sim_maze, usar_office, training]

if __name__ == "__main__":
    raise SystemExit(main())
