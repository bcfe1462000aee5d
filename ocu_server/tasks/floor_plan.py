"""The floor-plan annotation task (experiment 2): on leaving a search area the operator marks on
the floor plan each victim (x, alive/dead), each hazard (o, radiation/flammable/biohazard) and
the path driven. World frame, metres.

Scoring: marks are matched to the true items by minimum total distance (Hungarian assignment,
``scipy.optimize.linear_sum_assignment``); a pair farther apart than ``threshold_m`` is no match.
Unmatched truth = missing, unmatched marks = extra, matched with the wrong label = status/kind
error. Path error = symmetric mean closest-point distance between the drawn and the driven path,
both resampled by arc length.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from scipy import ndimage
from scipy.optimize import linear_sum_assignment
from scipy.spatial import cKDTree

from ocu_server.arena import Arena

__all__ = [
    "FloorPlanAnswer",
    "FloorPlanScore",
    "HazardMark",
    "PlacementConfig",
    "VictimMark",
    "match_marks",
    "path_error",
    "placements_of",
    "randomise_placements",
    "resample_path",
    "score_floor_plan",
]

Coord = Annotated[float, Field(allow_inf_nan=False, ge=-1.0e5, le=1.0e5)]
FloatArray = npt.NDArray[np.float64]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class VictimMark(_Model):
    x: Coord
    y: Coord
    status: Literal["alive", "dead"]


class HazardMark(_Model):
    x: Coord
    y: Coord
    kind: Literal["radiation", "flammable", "biohazard"]


class FloorPlanAnswer(_Model):
    """The operator's annotation: marks (m, world frame) and the drawn path [[x, y], ...]."""

    id: str | None = None
    victims: list[VictimMark] = Field(default_factory=list, max_length=100)
    hazards: list[HazardMark] = Field(default_factory=list, max_length=100)
    path: list[tuple[Coord, Coord]] = Field(default_factory=list, max_length=10000)


# -- placements ---------------------------------------------------------------------------
class PlacementConfig(_Model):
    """Where victims/hazards of an area may go: inside the region of that name, or free cells
    within ``radius_m`` of the waypoint of that name visible from it (line of sight), at least
    ``clearance_m`` from obstacles and ``min_separation_m`` from each other."""

    radius_m: float = Field(default=3.0, gt=0.0, le=100.0)
    clearance_m: float = Field(default=0.15, ge=0.0, le=5.0)
    min_separation_m: float = Field(default=0.75, ge=0.0, le=50.0)


def _visible(occ: npt.NDArray[np.bool_], origin: tuple[float, float], res: float,
             x0: float, y0: float, xs: FloatArray, ys: FloatArray) -> npt.NDArray[np.bool_]:
    """Line of sight from (x0, y0) to each point: no occupied cell sampled along the segment."""
    dist = np.hypot(xs - x0, ys - y0)
    n = max(math.ceil(float(dist.max(initial=0.0)) / (0.5 * res)), 1)
    f = np.linspace(0.0, 1.0, n + 1)[None, :]
    px = x0 + (xs[:, None] - x0) * f
    py = y0 + (ys[:, None] - y0) * f
    ix = np.clip(np.floor((px - origin[0]) / res).astype(np.int64), 0, occ.shape[1] - 1)
    iy = np.clip(np.floor((py - origin[1]) / res).astype(np.int64), 0, occ.shape[0] - 1)
    return np.asarray(~occ[iy, ix].any(axis=1))


def _candidates(arena: Arena, area: str, cfg: PlacementConfig) -> FloatArray | None:
    world = arena.world
    res = world.resolution
    occ = ~world.free
    clear = ndimage.distance_transform_edt(~occ) * res > cfg.clearance_m
    # Candidates on a ~0.1 m sub-grid: plenty for a uniform draw, and keeps the line-of-sight
    # test (candidates x samples along each ray) small.
    stride = max(1, round(0.1 / res))
    sub = np.zeros_like(clear)
    sub[::stride, ::stride] = True
    iy, ix = np.nonzero(clear & sub)
    xs, ys = world.cell_to_world(ix, iy)
    xs = np.asarray(xs, dtype=np.float64)
    ys = np.asarray(ys, dtype=np.float64)
    regions = {r.name: r for r in arena.scenario.regions}
    if area in regions:
        keep = regions[area].contains_points(xs, ys)
        return np.column_stack([xs[keep], ys[keep]])
    wps = arena.scenario.waypoints
    if area in wps:
        wx, wy = wps[area].x, wps[area].y
        near = np.hypot(xs - wx, ys - wy) <= cfg.radius_m
        xs, ys = xs[near], ys[near]
        vis = _visible(occ, (world.origin_x, world.origin_y), res, wx, wy, xs, ys)
        return np.column_stack([xs[vis], ys[vis]])
    return None


def randomise_placements(arena: Arena, rng: np.random.Generator,
                         config: PlacementConfig | None = None) -> Arena:
    """A copy of ``arena`` whose victims and hazards are placed uniformly at random within their
    ``area`` (a region name, or a waypoint name: visible free space around it). Items without an
    area, or whose area is unknown or has no room, keep their position."""
    cfg = config if config is not None else PlacementConfig()
    sc = arena.scenario
    cache: dict[str, FloatArray | None] = {}
    placed: dict[str, list[tuple[float, float]]] = {}
    new_victims: list[Any] = []
    new_hazards: list[Any] = []
    for items, out in ((sc.victims, new_victims), (sc.hazards, new_hazards)):
        for item in items:
            area = item.area
            if area is None:
                out.append(item)
                continue
            if area not in cache:
                cache[area] = _candidates(arena, area, cfg)
            cand = cache[area]
            taken = placed.setdefault(area, [])
            if cand is not None and len(taken) and len(cand):
                d = np.min(np.hypot(cand[:, None, 0] - np.array(taken)[None, :, 0],
                                    cand[:, None, 1] - np.array(taken)[None, :, 1]), axis=1)
                cand = cand[d >= cfg.min_separation_m]
            if cand is None or len(cand) == 0:
                out.append(item)
                continue
            x, y = cand[int(rng.integers(len(cand)))]
            taken.append((float(x), float(y)))
            out.append(item.model_copy(update={"x": round(float(x), 4), "y": round(float(y), 4)}))
    scenario = sc.model_copy(update={"victims": new_victims, "hazards": new_hazards})
    return dataclasses.replace(arena, scenario=scenario)


def placements_of(arena: Arena) -> dict[str, list[dict[str, Any]]]:
    """Victims and hazards of an arena as JSON-ready lists (what the trial row stores)."""
    sc = arena.scenario
    return {"victims": [v.model_dump() for v in sc.victims],
            "hazards": [h.model_dump() for h in sc.hazards]}


def with_placements(arena: Arena, placements: dict[str, Any]) -> Arena:
    """A copy of ``arena`` with the victims and hazards of ``placements`` (as
    :func:`placements_of` gives them, e.g. a trial row's)."""
    from ocu_server.arena.scenario import Hazard, Victim

    sc = arena.scenario.model_copy(update={
        "victims": [Victim.model_validate(v) for v in placements["victims"]],
        "hazards": [Hazard.model_validate(h) for h in placements["hazards"]]})
    return dataclasses.replace(arena, scenario=sc)


# -- scoring ------------------------------------------------------------------------------
@dataclass(frozen=True)
class MatchResult:
    matched: int
    missing: int
    extra: int
    label_errors: int
    mean_error_m: float | None  # mean distance of the matched pairs (m)


def match_marks(truth_xy: npt.ArrayLike, truth_labels: list[str], marks_xy: npt.ArrayLike,
                mark_labels: list[str], threshold_m: float = 1.0) -> MatchResult:
    """Match marks to truth (min total distance); pairs beyond ``threshold_m`` do not count."""
    t = np.asarray(truth_xy, dtype=np.float64).reshape(-1, 2)
    m = np.asarray(marks_xy, dtype=np.float64).reshape(-1, 2)
    if len(t) == 0 or len(m) == 0:
        return MatchResult(0, len(t), len(m), 0, None)
    d = np.hypot(t[:, None, 0] - m[None, :, 0], t[:, None, 1] - m[None, :, 1])
    # Pairs beyond the threshold get a prohibitive cost, so they are never preferred over
    # leaving items unmatched; they are dropped after the assignment.
    cost = np.where(d <= threshold_m, d, 1.0e6)
    rows, cols = linear_sum_assignment(cost)
    ok = d[rows, cols] <= threshold_m
    rows, cols = rows[ok], cols[ok]
    n = len(rows)
    label_errors = sum(1 for r, c in zip(rows, cols, strict=True)
                       if truth_labels[r] != mark_labels[c])
    return MatchResult(matched=n, missing=len(t) - n, extra=len(m) - n,
                       label_errors=int(label_errors),
                       mean_error_m=float(d[rows, cols].mean()) if n else None)


def resample_path(path: npt.ArrayLike, spacing_m: float = 0.05) -> FloatArray:
    """Points every ``spacing_m`` along a polyline (N x 2, m), ends included."""
    p = np.asarray(path, dtype=np.float64).reshape(-1, 2)
    if len(p) < 2:
        return p
    seg = np.hypot(*np.diff(p, axis=0).T)
    s = np.concatenate(([0.0], np.cumsum(seg)))
    if s[-1] <= 0.0:
        return p[:1]
    q = np.linspace(0.0, s[-1], max(math.ceil(s[-1] / spacing_m) + 1, 2))
    return np.column_stack([np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])])


def path_error(drawn: npt.ArrayLike, driven: npt.ArrayLike, spacing_m: float = 0.05
               ) -> float | None:
    """Symmetric mean closest-point distance (m) between two polylines (resampled); None when
    either is empty."""
    a = resample_path(drawn, spacing_m)
    b = resample_path(driven, spacing_m)
    if len(a) == 0 or len(b) == 0:
        return None
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    return float(0.5 * (np.mean(d_ab) + np.mean(d_ba)))


@dataclass(frozen=True)
class FloorPlanScore:
    """Scores of one annotation (distances in m)."""

    victims: MatchResult
    hazards: MatchResult
    path_error_m: float | None

    @property
    def errors(self) -> int:
        """All counting errors: missing + extra + wrong status/kind, victims and hazards."""
        return sum(r.missing + r.extra + r.label_errors for r in (self.victims, self.hazards))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"errors": self.errors, "path_error_m": self.path_error_m}
        for name, r in (("victim", self.victims), ("hazard", self.hazards)):
            out.update({f"{name}_matched": r.matched, f"{name}_missing": r.missing,
                        f"{name}_extra": r.extra, f"{name}_label_errors": r.label_errors,
                        f"{name}_position_error_m": r.mean_error_m})
        return out


def score_floor_plan(answer: FloorPlanAnswer, victims: list[dict[str, Any]],
                     hazards: list[dict[str, Any]], driven_path: npt.ArrayLike,
                     threshold_m: float = 1.0) -> FloorPlanScore:
    """Score an annotation against the true victims/hazards ({x, y, status|kind}) and the
    driven path (N x 2, m)."""
    vm = match_marks([[v["x"], v["y"]] for v in victims], [str(v["status"]) for v in victims],
                     [[m.x, m.y] for m in answer.victims], [m.status for m in answer.victims],
                     threshold_m)
    hm = match_marks([[h["x"], h["y"]] for h in hazards], [str(h["kind"]) for h in hazards],
                     [[m.x, m.y] for m in answer.hazards], [m.kind for m in answer.hazards],
                     threshold_m)
    pe = path_error(answer.path, driven_path) if answer.path else None
    return FloorPlanScore(victims=vm, hazards=hm, path_error_m=pe)
