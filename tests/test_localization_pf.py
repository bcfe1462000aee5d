"""AMCL-like particle filter: tracking a driven path, effect of laser noise, determinism."""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from pydantic import ValidationError

from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.nav.localization import ParticleFilter, ParticleFilterConfig
from ocu_server.sim.kinematics import DiffDrive, RobotState
from ocu_server.sim.laser import Laser
from ocu_server.sim.noise import LaserNoise
from ocu_server.sim.odometry import Odometry
from ocu_server.sim.synthetic import maze_map

WAYPOINTS = [(6.3, 3.5), (6.3, 0.6), (4.2, 0.6), (4.2, 3.5), (1.0, 3.5), (1.0, 5.5), (4.5, 5.5)]


@cache
def _laser() -> Laser:
    return Laser(maze_map())


def track(seed: int, noise_sigma: float) -> tuple[float, float, float, list[Pose2D]]:
    """Drive the waypoint loop at 20 Hz, laser at 10 Hz.

    Returns (mean and max position error of ``estimate()`` over all scans, final odometry
    error, the filter estimates at the filter updates).
    """
    laser = _laser()
    r_odom, r_pf, r_noise = (np.random.default_rng(s)
                             for s in np.random.SeedSequence(seed).spawn(3))
    state = RobotState(Pose2D(1.0, 3.5, 0.0))
    drive = DiffDrive()
    odom = Odometry(r_odom)
    pf = ParticleFilter(laser.world, ParticleFilterConfig(), laser.config, r_pf)
    pf.reset(state.pose, 0.1, 0.1)
    odom.update(state.pose)
    noise = LaserNoise(sigma_factor=noise_sigma)
    errs: list[float] = []
    ests: list[Pose2D] = []
    wi, tick = 0, 0
    while wi < len(WAYPOINTS) and tick < 20 * 200:
        gx, gy = WAYPOINTS[wi]
        p = state.pose
        if math.hypot(gx - p.x, gy - p.y) < 0.1:
            wi += 1
            continue
        e = wrap_angle(math.atan2(gy - p.y, gx - p.x) - p.theta)
        v = 0.4 * max(0.0, math.cos(e)) ** 4 if abs(e) < 1.0 else 0.0
        state = drive.step(state, Twist2D(v, 1.5 * e), 0.05)
        tick += 1
        o = odom.update(state.pose)
        if tick % 2 == 0:  # laser at 10 Hz
            ranges = laser.scan(state.pose)
            if noise_sigma > 0:
                ranges = noise.apply(ranges, r_noise, 0.02, 30.0)
            if pf.update(o, ranges):
                ests.append(pf.filter_estimate())
            # what a navigator sees at every scan: filter mean + odometry since the update
            errs.append(pf.estimate().distance_to(state.pose))
    assert wi == len(WAYPOINTS)
    return float(np.mean(errs)), float(np.max(errs)), odom.pose.distance_to(state.pose), ests


def test_tracks_driven_path_with_clean_laser() -> None:
    mean, worst, odo_err, ests = track(0, 0.0)
    assert len(ests) > 80  # ~60 s of driving, one update per 0.2 m / 0.5 rad
    assert mean < 0.1
    assert worst < 0.2
    assert mean < odo_err  # better than dead reckoning


def test_laser_noise_makes_localisation_worse() -> None:
    clean = [track(s, 0.0)[0] for s in (1, 2)]
    noisy = [track(s, 0.2)[0] for s in (1, 2)]
    print(f"mean localisation error clean {clean} noisy {noisy}")
    assert np.mean(noisy) > 1.2 * np.mean(clean)
    assert np.mean(noisy) < 0.3  # still tracking


def test_deterministic_for_a_seed() -> None:
    a = track(3, 0.2)[3]
    b = track(3, 0.2)[3]
    assert a == b
    c = track(4, 0.2)[3]
    assert a != c


def test_no_update_until_moved_and_estimate_statistics() -> None:
    laser = _laser()
    pf = ParticleFilter(laser.world, ParticleFilterConfig(num_particles=200), laser.config,
                        np.random.default_rng(0))
    pose = Pose2D(2.0, 3.5, math.pi - 0.01)  # near the +-pi seam: circular mean needed
    pf.reset(pose, 0.05, 0.05)
    est = pf.estimate()
    assert abs(wrap_angle(est.theta - pose.theta)) < 0.02
    cov = pf.covariance
    assert cov.shape == (3, 3)
    assert math.sqrt(cov[0, 0]) == pytest.approx(0.05, rel=0.2)
    assert math.sqrt(cov[2, 2]) == pytest.approx(0.05, rel=0.2)
    r = laser.scan(pose)
    assert pf.update(pose, r)  # first scan: sensor update
    assert not pf.update(Pose2D(2.1, 3.5, pose.theta), r)  # 0.1 m < update_min_d
    assert pf.update(Pose2D(2.25, 3.5, pose.theta), r)
    assert pf.update(Pose2D(2.25, 3.5, wrap_angle(pose.theta + 0.6)), r)
    assert pf.particles.shape == (200, 3)
    # between filter updates the estimate follows odometry (map->odom composition)
    before = pf.filter_estimate()
    moved = Pose2D(2.25, 3.5, wrap_angle(pose.theta + 0.6)).compose(0.1, 0.0, 0.05)
    pf.predict(moved)
    est = pf.estimate()
    assert pf.filter_estimate() == before
    expect = before.compose(0.1, 0.0, 0.05)
    assert est.as_tuple() == pytest.approx(expect.as_tuple(), abs=1e-9)
    assert pf.weights.sum() == pytest.approx(1.0)


def test_config_defaults_and_validation() -> None:
    c = ParticleFilterConfig()
    assert (c.alpha1, c.alpha2, c.alpha3, c.alpha4) == (0.005, 0.005, 0.010, 0.005)
    assert (c.update_min_d, c.resample_interval, c.max_beams) == (0.2, 2, 30)
    assert (c.z_hit, c.z_rand, c.sigma_hit, c.likelihood_max_dist) == (0.99, 0.05, 0.1, 2.0)
    with pytest.raises(ValidationError):
        ParticleFilterConfig(num_particles=50)
    with pytest.raises(ValidationError):
        ParticleFilterConfig(extra_thing=1)  # type: ignore[call-arg]
    with pytest.raises(ValueError):
        ParticleFilter(_laser().world)
