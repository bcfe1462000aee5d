"""Exact shortcuts in the per-tick code outside navigation: the recorder's compiled scan
packing, the body step's shared broad phase, the noise tracker's idle case."""

from __future__ import annotations

import math

import numpy as np

from ocu_server.arena import load_arena
from ocu_server.experiment.scans import _encode_ranges_numpy, encode_ranges
from ocu_server.geometry import Pose2D
from ocu_server.sim.collision import CONTACT_MARGIN_M, CollisionWorld
from ocu_server.sim.noise import NoiseRegionTracker


def test_compiled_encode_ranges_equals_numpy() -> None:
    rng = np.random.default_rng(5)
    for n in (0, 1, 5, 7, 271, 1081):
        for step in (1, 2, 3, 4, 5, 1000):
            for _ in range(40):
                r = rng.uniform(-5.0, 700.0, n) * rng.choice([1.0, 1e-3, 100.0], n)
                for value, share in ((np.inf, 0.1), (np.nan, 0.05), (-np.inf, 0.05),
                                     (30.0, 0.05), (0.005, 0.05), (0.015, 0.05)):
                    r[rng.random(n) < share] = value
                assert encode_ranges(r, 30.0, step) == _encode_ranges_numpy(r, 30.0, step)
    # a non-contiguous input and a list
    r = rng.uniform(0.0, 40.0, 2162)[::2]
    assert encode_ranges(r, 30.0, 4) == _encode_ranges_numpy(r, 30.0, 4)
    assert encode_ranges([1.0, 2.5, math.inf], 30.0) == _encode_ranges_numpy([1.0, 2.5, math.inf],
                                                                              30.0)


def test_broad_clear_is_monotone_and_means_no_penetration() -> None:
    arena = load_arena("sim_maze")
    cw = CollisionWorld(arena.world)
    w = arena.world
    rng = np.random.default_rng(6)
    margins = (0.0, 0.005, CONTACT_MARGIN_M, 0.05)
    n_clear = 0
    for _ in range(6000):
        pose = Pose2D(w.origin_x + rng.uniform(-0.5, w.width_m + 0.5),
                      w.origin_y + rng.uniform(-0.5, w.height_m + 0.5), rng.uniform(-4.0, 4.0))
        clear = [cw.broad_clear(pose, m) for m in margins]
        for i, c in enumerate(clear):
            if c:
                n_clear += 1
                assert all(clear[:i + 1])  # clear at a margin: clear at every smaller one
                for m in margins[:i + 1]:
                    assert cw.penetration(pose, m) == 0.0
                    assert not cw.footprint_collides(pose, m)
    assert n_clear > 1000


def test_idle_noise_tracker_reports_zero() -> None:
    tr = NoiseRegionTracker()
    assert tr.sigma_factor() == 0.0 and tr.sigma_factor(3.0) == 0.0
    tr.trigger(1.0, 2.0, 0.3)
    assert tr.sigma_factor(1.5) == 0.3
    tr.update(1.5, 0.0, 0.0)
    assert tr.sigma_factor(1.5) == 0.3
    tr.update(3.5, 0.0, 0.0)  # the trigger period is over
    assert tr.sigma_factor(3.5) == 0.0 and tr.sigma_factor() == 0.0
    assert tr.noise(4.0) is None
