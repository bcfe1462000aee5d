"""BOIR: Bayesian operator intent recognition over candidate goals (FOLLOWUPS.md section 4).

Per step, for each candidate goal i: ``A_i`` = |bearing of the goal in the robot frame| (deg,
0 = dead ahead) and ``P_i`` = path length from the robot's localised pose to the goal (m).
Likelihood ``L_i = exp(-(A_i/maxA)/wA) * exp(-(P_i/maxP)/wP)``; transition T with ``1 - delta``
on the diagonal and ``delta/(n-1)`` elsewhere; update ``b <- normalise(L * (T b))`` from uniform.

AIRM (explicit intent by click): a new goal click within ``airm_radius_m`` of a candidate c sets
the prior to ``airm_prior`` at c and ``(1 - airm_prior)/(n-1)`` elsewhere, then for k = 0..9
multiplies the update by ``D_k`` (``d_k = 0.95 - 0.06 k`` at c, ``(1 - d_k)/(n-1)`` elsewhere).
A different click ends the window early; the same click never re-triggers. Deviation from the
code (documented): the observations are recomputed every step, also inside the window.

Path lengths: the original asked the global planner once per goal per step; the candidates are
fixed, so one geodesic distance field per goal is computed once (Dijkstra on the static map's
inflated costmap, free cells only, 8-connected, geometric step lengths) and a step is n look-ups.

HierEMICS input ``m`` ([HB]): ``max(posterior)``; running mean for the first 5 steps (not
published, HierEMICS sees 0), then ``m <- 0.15 max + 0.85 m``, published rounded to 4 decimals.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from skimage.graph import MCP_Geometric

from ocu_server.geometry import Pose2D
from ocu_server.nav.costmap import INSCRIBED, Costmap

F64 = npt.NDArray[np.float64]


class BoirConfig(BaseModel):
    """BOIR parameters ([BO, BX] defaults; ``max_path_m`` "depends on the arena")."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool | None = Field(None, description="None = on when the switcher uses intent")
    rate_hz: float = Field(4.0, gt=0.0, description="update rate (Hz)")
    w_angle: float = Field(0.6, gt=0.0, description="bearing weight (temperature)")
    w_path: float = Field(0.4, gt=0.0, description="path-length weight (temperature)")
    max_angle_deg: float = Field(180.0, gt=0.0)
    max_path_m: float = Field(25.0, gt=0.0)
    delta: float = Field(0.2, ge=0.0, le=1.0, description="probability of changing goal")
    airm_radius_m: float = Field(4.0, ge=0.0, description="a click this near a goal = intent")
    airm_prior: float = Field(0.95, gt=0.0, lt=1.0)
    airm_step: float = Field(0.06, ge=0.0, description="d_k = airm_prior - airm_step * k")
    airm_window: int = Field(10, ge=0, description="AIRM iterations")
    smoothing: float = Field(0.15, gt=0.0, le=1.0, description="EMA factor of m [HB]")
    smoothing_warmup: int = Field(5, ge=0, description="running-mean steps of m [HB]")
    plan_resolution_m: float = Field(0.1, gt=0.0, description="distance-field cell size (m)")
    log_every: int = Field(4, ge=1, description="log an 'intent' event every n updates")


def likelihood(angles_deg: F64, paths_m: F64, cfg: BoirConfig) -> F64:
    """``L_i`` for bearings (deg, absolute) and path lengths (m)."""
    return np.asarray(np.exp(-(angles_deg / cfg.max_angle_deg) / cfg.w_angle)
                      * np.exp(-(paths_m / cfg.max_path_m) / cfg.w_path), dtype=np.float64)


class Boir:
    """The recursive estimate over ``n`` goals (pure maths, no map)."""

    def __init__(self, n: int, config: BoirConfig | None = None) -> None:
        if n < 1:
            raise ValueError("BOIR needs at least one candidate goal")
        self.n = n
        self.config = cfg = config or BoirConfig()
        off = cfg.delta / (n - 1) if n > 1 else 0.0
        self.transition: F64 = np.full((n, n), off)
        np.fill_diagonal(self.transition, 1.0 - cfg.delta if n > 1 else 1.0)
        self.belief: F64 = np.full(n, 1.0 / n)
        self._airm_goal: int | None = None
        self._airm_k = 0

    def reset(self) -> None:
        self.belief = np.full(self.n, 1.0 / self.n)
        self._airm_goal, self._airm_k = None, 0

    @property
    def airm_active(self) -> int | None:
        """The clicked goal while the AIRM window runs, else None."""
        return self._airm_goal

    def click(self, goal: int) -> None:
        """An explicit intent (a click near ``goal``): reset the prior and start the window."""
        cfg, n = self.config, self.n
        b = np.full(n, (1.0 - cfg.airm_prior) / (n - 1) if n > 1 else 0.0)
        b[goal] = cfg.airm_prior if n > 1 else 1.0
        self.belief = b
        self._airm_goal, self._airm_k = goal, 0

    def cancel_window(self) -> None:
        self._airm_goal, self._airm_k = None, 0

    def step(self, lik: F64) -> F64:
        """One update with likelihoods ``lik`` (n,); returns the posterior."""
        pred = self.transition @ self.belief
        post = lik * pred
        c = self._airm_goal
        if c is not None:
            cfg, n = self.config, self.n
            d = cfg.airm_prior - cfg.airm_step * self._airm_k
            dk = np.full(n, (1.0 - d) / (n - 1) if n > 1 else 0.0)
            dk[c] = d
            post = post * dk
            self._airm_k += 1
            if self._airm_k >= cfg.airm_window:
                self._airm_goal = None
        total = float(post.sum())
        # All-zero (every goal infinitely unlikely): keep the prediction.
        self.belief = post / total if total > 0.0 and math.isfinite(total) else pred
        return self.belief


class MaxPosteriorSmoother:
    """[HB]'s ``/max_posterior``: running mean for ``warmup`` steps, then an EMA."""

    def __init__(self, factor: float = 0.15, warmup: int = 5) -> None:
        self.factor, self.warmup = factor, warmup
        self.value = 0.0
        self.count = 0
        self._sum = 0.0

    def update(self, x: float) -> float | None:
        """Add one maximum; returns the published value (rounded to 4 decimals) or None."""
        self.count += 1
        if self.count <= self.warmup:
            self._sum += x
            self.value = self._sum / self.count
            return None
        self.value = self.factor * x + (1.0 - self.factor) * self.value
        return round(self.value, 4)


@dataclass(frozen=True)
class Goal:
    name: str
    x: float
    y: float


class IntentEstimator:
    """BOIR on an arena: candidate goals, distance fields, clicks, the smoothed maximum."""

    def __init__(self, goals: list[Goal], costmap: Costmap,
                 config: BoirConfig | None = None) -> None:
        self.config = cfg = config or BoirConfig()
        self.goals = goals
        self.boir = Boir(len(goals), cfg)
        self.smoother = MaxPosteriorSmoother(cfg.smoothing, cfg.smoothing_warmup)
        self.published: float | None = None
        self.updates = 0
        self._last_click: tuple[float, float] | None = None
        self._fields, self._res, self._ox, self._oy = self._distance_fields(costmap)
        self.angles_deg: F64 = np.zeros(len(goals))
        self.paths_m: F64 = np.zeros(len(goals))

    def _distance_fields(self, cm: Costmap) -> tuple[list[F64], float, float, float]:
        f = max(1, round(self.config.plan_resolution_m / cm.resolution))
        h, w = math.ceil(cm.height / f), math.ceil(cm.width / f)
        pad = np.full((h * f, w * f), 255, dtype=np.uint8)
        pad[:cm.height, :cm.width] = cm.data
        blocked = (pad >= INSCRIBED).reshape(h, f, w, f).mean(axis=(1, 3)) > 0.5
        trav = np.where(blocked, np.inf, 1.0)
        res = cm.resolution * f
        fields: list[F64] = []
        for g in self.goals:
            r = int((g.y - cm.origin_y) / res)
            c = int((g.x - cm.origin_x) / res)
            r, c = min(max(r, 0), h - 1), min(max(c, 0), w - 1)
            if not np.isfinite(trav[r, c]):
                free = np.argwhere(np.isfinite(trav))
                if len(free) == 0:
                    fields.append(np.full((h, w), np.inf))
                    continue
                r, c = (int(v) for v in free[np.argmin(np.hypot(*(free - (r, c)).T))])
            cum, _ = MCP_Geometric(trav, fully_connected=True).find_costs([(r, c)])
            fields.append(np.asarray(cum, dtype=np.float64) * res)
        return fields, res, cm.origin_x, cm.origin_y

    def observe(self, pose: Pose2D) -> tuple[F64, F64]:
        """Bearings (deg) and path lengths (m) of every goal from ``pose``."""
        n = len(self.goals)
        ang = np.empty(n)
        path = np.empty(n)
        c, s = math.cos(pose.theta), math.sin(pose.theta)
        for i, g in enumerate(self.goals):
            dx, dy = g.x - pose.x, g.y - pose.y
            ang[i] = abs(math.degrees(math.atan2(-s * dx + c * dy, c * dx + s * dy)))
            fld = self._fields[i]
            r = int((pose.y - self._oy) / self._res)
            col = int((pose.x - self._ox) / self._res)
            d = math.inf
            if 0 <= r < fld.shape[0] and 0 <= col < fld.shape[1]:
                d = float(fld[r, col])
                if not math.isfinite(d):  # e.g. inside inflation: nearest finite neighbour
                    win = fld[max(r - 3, 0):r + 4, max(col - 3, 0):col + 4]
                    fin = win[np.isfinite(win)]
                    d = float(fin.min()) + 3 * self._res if fin.size else math.inf
            path[i] = d if math.isfinite(d) else math.hypot(dx, dy) * 3.0
        return ang, path

    def update(self, pose: Pose2D) -> F64:
        """One BOIR step from the robot's localised pose; returns the posterior."""
        self.angles_deg, self.paths_m = self.observe(pose)
        post = self.boir.step(likelihood(self.angles_deg, self.paths_m, self.config))
        self.published = self.smoother.update(float(post.max()))
        self.updates += 1
        return post

    def on_goal_click(self, x: float, y: float) -> int | None:
        """A navigation-goal click (m): starts AIRM if it is new and near a candidate."""
        if self._last_click == (x, y):
            return None
        self._last_click = (x, y)
        d = [math.hypot(g.x - x, g.y - y) for g in self.goals]
        i = int(np.argmin(d))
        if d[i] <= self.config.airm_radius_m:
            self.boir.click(i)
            return i
        self.boir.cancel_window()
        return None

    @property
    def m(self) -> float:
        """The HierEMICS input: the published smoothed maximum, 0 before the first one."""
        return self.published if self.published is not None else 0.0

    def to_dict(self) -> dict[str, Any]:
        """``state.intent`` for the OCU and the log."""
        b = self.boir.belief
        best = int(np.argmax(b))
        return {"goals": [{"name": g.name, "x": g.x, "y": g.y, "p": round(float(p), 5)}
                          for g, p in zip(self.goals, b, strict=True)],
                "most_probable": self.goals[best].name, "max_posterior": self.published,
                "airm_goal": (None if self.boir.airm_active is None
                              else self.goals[self.boir.airm_active].name),
                "updates": self.updates}
