"""AMCL-like Monte Carlo localisation on the static map (map frame, m, rad).

Follows ROS ``amcl`` (2017) closely where it matters for behaviour:

- motion: ``sample_motion_model_odometry`` (diff model, alphas 1..4) applied to the odometry
  increment accumulated since the last filter update; the filter only updates once the robot
  has moved more than ``update_min_d`` (m) or turned more than ``update_min_a`` (rad);
- sensor: likelihood field (Euclidean distance transform of the occupied cells, clipped at
  ``likelihood_max_dist``) on ``max_beams`` evenly subsampled beams, beams at max range
  skipped; per beam ``pz = z_hit exp(-d^2 / 2 sigma_hit^2) + z_rand / range_max`` combined as
  AMCL does, ``w *= 1 + sum(pz^3)``; ``z_hit``/``z_rand`` are used as given (EMICS.md's
  0.99 / 0.05) as unnormalised mixture weights, like AMCL which does not normalise them;
- resampling: low-variance (systematic) every ``resample_interval`` sensor updates.

Deviation: a fixed particle count (``num_particles``, default 500, within AMCL's
``[min_particles, max_particles]`` = [100, 2000]) instead of KLD-adaptive sampling. It gives
a constant, predictable per-update cost and a simpler deterministic random stream; tracking
from a known start (the use case here) does not need the adaptive growth. No recovery
(alpha_slow / alpha_fast random injection: AMCL's defaults disable it too).
The filter mean is the weighted mean (circular mean for theta), not AMCL's best-cluster mean;
``estimate()`` composes it with the odometry motion since the last filter update (AMCL's
map -> odom transform), ``filter_estimate()`` is the bare mean.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy import ndimage

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D, wrap_angle
from ocu_server.nav import localization_kernels
from ocu_server.sim import libm
from ocu_server.sim.laser import LaserConfig

FloatArray = npt.NDArray[np.float64]


class ParticleFilterConfig(BaseModel):
    """AMCL parameters (EMICS.md 2017 configuration); units m, rad, s."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    min_particles: int = Field(100, ge=1)
    max_particles: int = Field(2000, ge=1)
    num_particles: int = Field(500, ge=1, le=100_000)
    alpha1: float = Field(0.005, ge=0.0, le=10.0)  # rot noise from rot
    alpha2: float = Field(0.005, ge=0.0, le=10.0)  # rot noise from trans
    alpha3: float = Field(0.010, ge=0.0, le=10.0)  # trans noise from trans
    alpha4: float = Field(0.005, ge=0.0, le=10.0)  # trans noise from rot
    update_min_d: float = Field(0.2, ge=0.0)
    update_min_a: float = Field(0.5, ge=0.0)
    resample_interval: int = Field(2, ge=1)
    z_hit: float = Field(0.99, ge=0.0, le=1.0)
    z_rand: float = Field(0.05, ge=0.0, le=1.0)
    sigma_hit: float = Field(0.1, gt=0.0)
    max_beams: int = Field(30, ge=2)
    laser_max_range: float | None = Field(None, gt=0.0)  # None: the laser's range_max
    likelihood_max_dist: float = Field(2.0, gt=0.0)

    @model_validator(mode="after")
    def _check(self) -> ParticleFilterConfig:
        if not self.min_particles <= self.num_particles <= self.max_particles:
            raise ValueError("num_particles must be within [min_particles, max_particles]")
        return self


def _angle_diff(a: FloatArray | float, b: FloatArray | float) -> FloatArray:
    d: FloatArray = (np.asarray(a) - np.asarray(b) + np.pi) % (2.0 * np.pi) - np.pi
    return d


class ParticleFilter:
    """Particle filter localiser; ``update(odom_pose, ranges)`` per laser scan."""

    def __init__(self, static_map: OccupancyMap, config: ParticleFilterConfig | None = None,
                 laser_config: LaserConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        self.map = static_map
        self.config = config if config is not None else ParticleFilterConfig()
        self.laser_config = laser_config if laser_config is not None else LaserConfig()
        if rng is None:
            raise ValueError("a numpy Generator is required (no global RNG)")
        self._rng = rng
        c = self.config
        occ = static_map.occupied
        if occ.any():
            dist = ndimage.distance_transform_edt(~occ) * static_map.resolution
        else:
            dist = np.full(occ.shape, np.inf)
        # likelihood field: precomputed Gaussian term per cell, padded by one cell that
        # holds the off-map value (distance = likelihood_max_dist)
        d = np.minimum(dist, c.likelihood_max_dist)
        pad = np.full((occ.shape[0] + 2, occ.shape[1] + 2), c.likelihood_max_dist)
        pad[1:-1, 1:-1] = d
        self._range_max = (c.laser_max_range if c.laser_max_range is not None
                           else self.laser_config.range_max)
        self._pz = (c.z_hit * np.exp(-(pad * pad) / (2.0 * c.sigma_hit**2))
                    + c.z_rand / self._range_max).ravel()
        self._pad_w = occ.shape[1] + 2
        self._pad_h = occ.shape[0] + 2
        n_all = self.laser_config.num_beams
        nb = min(c.max_beams, n_all)
        self._beam_idx = np.round(np.linspace(0, n_all - 1, nb)).astype(np.intp)
        self._beam_ang = self.laser_config.angles()[self._beam_idx]
        n = c.num_particles
        self._p = np.zeros((n, 3))
        self._w = np.full(n, 1.0 / n)
        self._odom_ref: Pose2D | None = None  # odometry pose at the last filter update
        self._odom_last: Pose2D | None = None  # latest odometry pose seen
        self._resample_count = 0
        self.updates = 0
        self._mean: Pose2D | None = None  # filter_estimate() of the current particles
        # compiled trigonometry where it equals numpy's (the same bits either way)
        self._compiled_trig = libm.compiled_trig_is_numpy()

    # -- state ----------------------------------------------------------------------------
    @property
    def particles(self) -> FloatArray:
        """(N, 3) particle poses x, y, theta (map frame) — a copy."""
        return self._p.copy()

    @property
    def weights(self) -> FloatArray:
        """(N,) normalised weights — a copy."""
        return self._w.copy()

    def reset(self, pose: Pose2D, std_xy: float = 0.1, std_theta: float = 0.1) -> None:
        """Re-initialise the particles around ``pose`` (Gaussian, m and rad std)."""
        n = self.config.num_particles
        z = self._rng.standard_normal((n, 3))
        self._p[:, 0] = pose.x + std_xy * z[:, 0]
        self._p[:, 1] = pose.y + std_xy * z[:, 1]
        self._p[:, 2] = _angle_diff(pose.theta + std_theta * z[:, 2], 0.0)
        self._w[:] = 1.0 / n
        self._mean = None
        self._odom_ref = None
        self._odom_last = None
        self._resample_count = 0

    def estimate(self) -> Pose2D:
        """Current map-frame pose estimate: the filter mean at the last filter update composed
        with the odometry motion since then (as AMCL's map->odom transform does), so the
        estimate moves smoothly between the (0.2 m / 0.5 rad spaced) filter updates."""
        mean = self.filter_estimate()
        ref, last = self._odom_ref, self._odom_last
        if ref is None or last is None:
            return mean
        c, s = math.cos(ref.theta), math.sin(ref.theta)
        dx, dy = last.x - ref.x, last.y - ref.y
        return mean.compose(c * dx + s * dy, -s * dx + c * dy, wrap_angle(last.theta - ref.theta))

    def filter_estimate(self) -> Pose2D:
        """Weighted mean of the particles (circular mean for theta), map frame. Computed once
        per filter update (the particles change only there and in :meth:`reset`)."""
        if self._mean is None:
            w = self._w
            th = math.atan2(float(w @ np.sin(self._p[:, 2])), float(w @ np.cos(self._p[:, 2])))
            self._mean = Pose2D(float(w @ self._p[:, 0]), float(w @ self._p[:, 1]),
                                wrap_angle(th))
        return self._mean

    @property
    def covariance(self) -> FloatArray:
        """3x3 weighted covariance of (x, y, theta) (theta deviations wrapped)."""
        e = self.filter_estimate()
        d = self._p - np.array([e.x, e.y, e.theta])
        d[:, 2] = _angle_diff(d[:, 2], 0.0)
        cov: FloatArray = (d * self._w[:, None]).T @ d
        return cov

    # -- update ---------------------------------------------------------------------------
    def update(self, odom_pose: Pose2D, ranges: FloatArray) -> bool:
        """Feed the odometry pose (odom frame) and a scan (m, the laser's beams).

        Returns True when a filter update (motion + sensor, maybe resampling) was performed:
        on the first call, and whenever the odometry moved more than update_min_d / min_a
        since the last update.
        """
        c = self.config
        self._odom_last = odom_pose
        if self._odom_ref is None:
            self._odom_ref = odom_pose
        else:
            ref = self._odom_ref
            dx, dy = odom_pose.x - ref.x, odom_pose.y - ref.y
            dth = wrap_angle(odom_pose.theta - ref.theta)
            if math.hypot(dx, dy) < c.update_min_d and abs(dth) < c.update_min_a:
                return False
            self._motion(ref, odom_pose)
            self._odom_ref = odom_pose
        self._mean = None
        self._sensor(np.asarray(ranges, dtype=np.float64))
        self._resample_count += 1
        if self._resample_count % c.resample_interval == 0:
            self._resample()
        self.updates += 1
        return True

    def predict(self, odom_pose: Pose2D) -> None:
        """Record odometry between scans: moves :meth:`estimate` by the odometry delta; the
        particles themselves move at the next :meth:`update` (as in AMCL)."""
        self._odom_last = odom_pose

    def _motion(self, p0: Pose2D, p1: Pose2D) -> None:
        """AMCL sample_motion_model_odometry for all particles."""
        c = self.config
        dx, dy = p1.x - p0.x, p1.y - p0.y
        trans = math.hypot(dx, dy)
        rot1 = wrap_angle(math.atan2(dy, dx) - p0.theta) if trans >= 0.01 else 0.0
        rot2 = wrap_angle(p1.theta - p0.theta - rot1)
        # noise magnitudes treat driving backwards like forwards (AMCL's min with angle+pi)
        r1n = min(abs(wrap_angle(rot1)), abs(wrap_angle(rot1 - math.pi)))
        r2n = min(abs(wrap_angle(rot2)), abs(wrap_angle(rot2 - math.pi)))
        s_r1 = math.sqrt(c.alpha1 * r1n * r1n + c.alpha2 * trans * trans)
        s_t = math.sqrt(c.alpha3 * trans * trans + c.alpha4 * (r1n * r1n + r2n * r2n))
        s_r2 = math.sqrt(c.alpha1 * r2n * r2n + c.alpha2 * trans * trans)
        n = self._p.shape[0]
        z = self._rng.standard_normal((n, 3))
        if self._compiled_trig:
            localization_kernels.motion(self._p, z, rot1, s_r1, trans, s_t, rot2, s_r2)
        else:
            self._motion_numpy(z, rot1, s_r1, trans, s_t, rot2, s_r2)

    def _motion_numpy(self, z: FloatArray, rot1: float, s_r1: float, trans: float, s_t: float,
                      rot2: float, s_r2: float) -> None:
        """The numpy form of :func:`localization_kernels.motion` (the same bits)."""
        r1 = rot1 - s_r1 * z[:, 0]
        tr = trans - s_t * z[:, 1]
        r2 = rot2 - s_r2 * z[:, 2]
        th = self._p[:, 2] + r1
        self._p[:, 0] += tr * np.cos(th)
        self._p[:, 1] += tr * np.sin(th)
        self._p[:, 2] = _angle_diff(th + r2, 0.0)

    def _sensor(self, ranges: FloatArray) -> None:
        """Likelihood-field weighting of all particles, vectorised over particles x beams."""
        lc = self.laser_config
        r = ranges[self._beam_idx]
        use = np.isfinite(r) & (r < self._range_max) & (r < lc.range_max) & (r >= lc.range_min)
        if not use.any():
            return
        r = r[use]
        ang = self._beam_ang[use]
        like = self._likelihood(r, ang)
        w = self._w * like
        total = float(w.sum())
        if total > 0.0 and math.isfinite(total):
            self._w = w / total
        else:
            self._w = np.full_like(self._w, 1.0 / self._w.shape[0])

    def _beam_trig(self, ang: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray,
                                                   FloatArray]:
        """Laser origins (x, y) per particle and cos / sin of every (particle, beam) angle."""
        lc = self.laser_config
        x, y, th = self._p[:, 0], self._p[:, 1], self._p[:, 2]
        ct, st = np.cos(th), np.sin(th)
        ox = x + ct * lc.mount_x - st * lc.mount_y
        oy = y + st * lc.mount_x + ct * lc.mount_y
        a = th[:, None] + ang[None, :]
        return ox, oy, np.cos(a), np.sin(a)

    def _likelihood(self, r: FloatArray, ang: FloatArray) -> FloatArray:
        """``1 + sum_beams pz^3`` per particle (ranges ``r`` at beam angles ``ang``); the
        trigonometry in numpy, the look-ups and sums compiled
        (:func:`localization_kernels.likelihood`), or all of it compiled
        (:func:`localization_kernels.likelihood_trig`) where compiled trigonometry equals
        numpy's; bit-identical to :meth:`_likelihood_numpy`."""
        m = self.map
        if self._compiled_trig:
            lc = self.laser_config
            return localization_kernels.likelihood_trig(
                self._p, np.ascontiguousarray(r), np.ascontiguousarray(ang), lc.mount_x,
                lc.mount_y, self._pz, m.origin_x, m.origin_y, 1.0 / m.resolution, self._pad_w,
                self._pad_h)
        ox, oy, ca, sa = self._beam_trig(ang)
        return localization_kernels.likelihood(
            ox, oy, np.ascontiguousarray(r), ca, sa, self._pz, m.origin_x, m.origin_y,
            1.0 / m.resolution, self._pad_w, self._pad_h)

    def _likelihood_numpy(self, r: FloatArray, ang: FloatArray) -> FloatArray:
        """The numpy reference of :meth:`_likelihood`."""
        ox, oy, ca, sa = self._beam_trig(ang)
        ex = ox[:, None] + r[None, :] * ca
        ey = oy[:, None] + r[None, :] * sa
        m = self.map
        inv = 1.0 / m.resolution
        # padded grid: index 0 and W+1 are the off-map border
        ix = np.clip(np.floor((ex - m.origin_x) * inv) + 1.0, 0, self._pad_w - 1).astype(np.intp)
        iy = np.clip(np.floor((ey - m.origin_y) * inv) + 1.0, 0, self._pad_h - 1).astype(np.intp)
        pz = self._pz[iy * self._pad_w + ix]
        like: FloatArray = 1.0 + np.sum(pz * pz * pz, axis=1)
        return like

    def _resample(self) -> None:
        """Low-variance (systematic) resampling; weights become uniform."""
        n = self._p.shape[0]
        cdf = np.cumsum(self._w)
        cdf[-1] = 1.0
        u = (self._rng.random() + np.arange(n)) / n
        idx = np.searchsorted(cdf, u, side="right")
        self._p = self._p[np.minimum(idx, n - 1)]
        self._w = np.full(n, 1.0 / n)
