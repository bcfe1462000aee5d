"""The kernels that compute libm's sin / cos / atan2 themselves (the laser's whole scan, the
particle filter's sensor model and motion) give numpy's bits: on sample arguments, on random
poses and particle sets, and over the real inputs of a trial (the same trial run with the
numpy-trigonometry paths). On a platform where compiled and numpy trigonometry differ the
callers keep the numpy paths (``libm.compiled_trig_is_numpy``), tested here too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D
from ocu_server.nav import localization_kernels
from ocu_server.nav.localization import ParticleFilter
from ocu_server.sim import libm
from ocu_server.sim.laser import Laser
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event

needs_libm = pytest.mark.skipif(not libm.compiled_trig_is_numpy(),
                                reason="compiled sin/cos/atan2 differ from numpy's here: the "
                                       "numpy paths are used")


def test_guard_is_the_comparison_on_the_sample() -> None:
    x, y = libm.sample()
    s, c, a = libm.compiled_values(x, y)
    same = (s.tobytes() == np.sin(x).tobytes() and c.tobytes() == np.cos(x).tobytes()
            and a.tobytes() == np.arctan2(y, x).tobytes())
    assert libm.compiled_trig_is_numpy() is same
    # the sample covers what the kernels see: beam angles + headings, map coordinates
    assert x.min() < -4.0 * math.pi + 0.1 and x.max() > 4.0 * math.pi - 0.1
    assert np.count_nonzero(x == 0.0) >= 2


@needs_libm
def test_compiled_laser_scan_equals_numpy() -> None:
    arena = load_arena("sim_maze")
    laser = Laser(arena.world)
    assert laser._compiled_trig
    w = arena.world
    rng = np.random.default_rng(7)
    for _ in range(800):
        # on and off the map, inside obstacles included, headings beyond +-2 pi
        pose = Pose2D(w.origin_x + rng.uniform(-1.0, w.width * w.resolution + 1.0),
                      w.origin_y + rng.uniform(-1.0, w.height * w.resolution + 1.0),
                      rng.uniform(-7.0, 7.0))
        got = laser.scan(pose).tobytes()
        assert got == laser.scan_numpy_trig(pose).tobytes() == laser.scan_numpy(pose).tobytes()
    for th in (math.pi, -math.pi, 0.0, -0.0, math.pi / 2, math.radians(0.125)):
        pose = Pose2D(5.0, 3.0, th)
        assert laser.scan(pose).tobytes() == laser.scan_numpy(pose).tobytes()
    # a NaN position: no face is kept, every beam at range_max, as the numpy-trig path
    nan = Pose2D(math.nan, 3.0, 0.0)
    assert laser.scan(nan).tobytes() == laser.scan_numpy_trig(nan).tobytes()
    assert np.all(laser.scan(nan) == laser.config.range_max)


def test_laser_without_compiled_trig_uses_numpy_trig() -> None:
    arena = load_arena("sim_maze")
    laser = Laser(arena.world)
    laser._compiled_trig = False
    pose = Pose2D(4.0, 5.0, 0.4)
    assert laser.scan(pose).tobytes() == laser.scan_numpy(pose).tobytes()


@needs_libm
def test_compiled_sensor_model_and_motion_equal_numpy() -> None:
    arena = load_arena("sim_maze")
    pf = ParticleFilter(arena.static_map, rng=np.random.default_rng(0))
    laser = Laser(arena.world)
    rng = np.random.default_rng(3)
    for _ in range(120):
        pose = Pose2D(rng.uniform(-1.0, 12.0), rng.uniform(-1.0, 14.0), rng.uniform(-3.2, 3.2))
        pf.reset(pose, std_xy=float(rng.uniform(0.01, 3.0)), std_theta=float(rng.uniform(0, 3)))
        r = laser.scan(pose)[pf._beam_idx] * rng.uniform(0.5, 1.5)
        for nb in (30, 29, 17, 9, 8, 7, 3, 1):
            idx = np.sort(rng.choice(30, nb, replace=False))
            got = pf._likelihood(r[idx], pf._beam_ang[idx])
            assert got.tobytes() == pf._likelihood_numpy(r[idx], pf._beam_ang[idx]).tobytes()
        p0 = pf._p.copy()
        z = rng.standard_normal(p0.shape) * rng.choice([1e-3, 1.0, 30.0])
        args = (float(rng.normal()), float(rng.uniform(0, 0.3)), float(rng.normal(0, 0.3)),
                float(rng.uniform(0, 0.2)), float(rng.normal()), float(rng.uniform(0, 0.3)))
        pf._motion_numpy(z, *args)
        ref = pf._p.copy()
        pf._p[:] = p0
        localization_kernels.motion(pf._p, z, *args)
        assert pf._p.tobytes() == ref.tobytes()


def _trajectory(compiled: bool, ticks: int) -> tuple[bytes, int]:
    """Per-tick true pose, estimate and command of the autonomy route (AMCL, laser noise on),
    with the compiled-trigonometry kernels on or off; and the filter's update count."""
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="autonomy"), seed=0)
    trial.laser._compiled_trig = compiled
    assert trial.localiser is not None
    trial.localiser._compiled_trig = compiled
    op = make_operator("waypoints", arena, 0)
    rows = []
    events: list[Event] = []
    for _ in range(ticks):
        events = trial.step(op.act(trial.snapshot(), events))
        st = trial.snapshot()
        rows.append((st.pose.x, st.pose.y, st.pose.theta, st.pose_estimate.x,
                     st.pose_estimate.y, st.pose_estimate.theta, st.cmd.v, st.cmd.w))
    return np.array(rows).tobytes(), trial.localiser.updates


@needs_libm
def test_trial_with_compiled_trig_equals_numpy_trig() -> None:
    """The real inputs: 80 s of the route (1600 ticks, 800 scans, ~120 filter updates)."""
    got, n_got = _trajectory(True, 1600)
    ref, n_ref = _trajectory(False, 1600)
    assert n_got == n_ref > 50
    assert got == ref
