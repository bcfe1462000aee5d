"""Median per-call cost of the simulation hot paths and one particle-filter update.

Run: ``.venv/bin/python benchmarks/bench_sim.py`` (add ``--arena`` to also drive the sim_maze
route A -> B -> A with the particle filter and print the localisation error, clean vs noisy).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.nav.localization import ParticleFilter, ParticleFilterConfig
from ocu_server.sim.collision import Body, CollisionWorld
from ocu_server.sim.kinematics import DiffDrive, RobotState
from ocu_server.sim.laser import Laser
from ocu_server.sim.noise import LaserNoise
from ocu_server.sim.synthetic import maze_map


def median_ms(fn: Callable[[int], object], n: int) -> float:
    for i in range(min(5, n)):
        fn(i)
    ts = []
    for i in range(n):
        t0 = time.perf_counter()
        fn(i)
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts)) * 1e3


def main() -> None:
    m = maze_map()
    rng = np.random.default_rng(0)
    poses: list[Pose2D] = []
    while len(poses) < 64:
        x, y = rng.uniform(0.3, 10.4), rng.uniform(0.3, 13.2)
        if m.value_at(x, y) == 0 and m.value_at(x - 0.15, y) == 0:
            poses.append(Pose2D(x, y, rng.uniform(-math.pi, math.pi)))
    t0 = time.perf_counter()
    laser = Laser(m)
    t_build = (time.perf_counter() - t0) * 1e3
    print(f"map {m.width}x{m.height} cells, {laser.faces.count} merged faces, "
          f"laser build {t_build:.1f} ms")
    print(f"laser scan (1081 beams)          : "
          f"{median_ms(lambda i: laser.scan(poses[i % 64]), 2000):.3f} ms median")
    ranges = [laser.scan(p) for p in poses]
    noise = LaserNoise()
    print(f"laser noise apply                : "
          f"{median_ms(lambda i: noise.apply(ranges[i % 64], rng, 0.02, 30.0), 2000):.3f} ms")
    cw = CollisionWorld(m)
    print(f"footprint_collides               : "
          f"{median_ms(lambda i: cw.footprint_collides(poses[i % 64]), 5000):.4f} ms")
    # a 0.5 m radius circle in the open (v = 0.4, w = 0.8)
    body = Body(cw, DiffDrive(), RobotState(Pose2D(6.0, 10.5, 0.0), 0.4, 0.8))
    print(f"Body.step (free space)           : "
          f"{median_ms(lambda i: body.step(Twist2D(0.4, 0.8), 0.05), 2000):.4f} ms")
    near = Body(cw, DiffDrive(), RobotState(Pose2D(0.4, 3.5, math.pi / 2)))
    print(f"Body.step (spinning by a wall)   : "
          f"{median_ms(lambda i: near.step(Twist2D(0.0, 0.3), 0.05), 500):.4f} ms")
    wall = Body(cw, DiffDrive(), RobotState(Pose2D(0.5, 3.5, math.pi)))
    print(f"Body.step (pushing a wall)       : "
          f"{median_ms(lambda i: wall.step(Twist2D(0.4, 0.0), 0.05), 500):.4f} ms")
    pf = ParticleFilter(m, ParticleFilterConfig(num_particles=500), laser.config,
                        np.random.default_rng(1))
    pf.reset(poses[0])
    odo = [Pose2D(0.25 * k, 0.0, 0.0) for k in range(10_000)]
    print(f"particle filter update (500 x 30): "
          f"{median_ms(lambda i: pf.update(odo[i + 1], ranges[i % 64]), 500):.3f} ms median")


def arena_localisation(seed: int, noise_everywhere: bool) -> tuple[float, float, float]:
    """Drive sim_maze start -> B -> A on a cost-weighted grid path; (mean err, max err, s)."""
    from scipy import ndimage
    from skimage.graph import MCP_Geometric

    from ocu_server.arena.loader import load_arena
    from ocu_server.geometry import wrap_angle
    from ocu_server.sim.odometry import Odometry

    arena = load_arena("sim_maze")
    world, sc = arena.world, arena.scenario
    clear = ndimage.distance_transform_edt(~world.occupied) * world.resolution
    cost = np.where(clear > 0.33, 1.0 + 2.0 / np.maximum(clear, 0.01), np.inf)

    def plan(x0: float, y0: float, x1: float, y1: float) -> npt.NDArray[np.float64]:
        mcp = MCP_Geometric(cost)
        (sx, sy), (gx, gy) = world.world_to_cell(x0, y0), world.world_to_cell(x1, y1)
        mcp.find_costs([(int(sy), int(sx))], [(int(gy), int(gx))])
        cells = np.array(mcp.traceback((int(gy), int(gx))))
        xs, ys = world.cell_to_world(cells[:, 1], cells[:, 0])
        return np.stack((xs, ys), axis=1)

    a, b = sc.waypoints["A"], sc.waypoints["B"]
    path = np.concatenate((plan(sc.start.x, sc.start.y, b.x, b.y), plan(b.x, b.y, a.x, a.y)))
    regions = [r for r in sc.regions if r.kind == "laser_noise"]
    r_odom, r_pf, r_noise = (np.random.default_rng(s)
                             for s in np.random.SeedSequence(seed).spawn(3))
    laser = Laser(world)
    body = Body(CollisionWorld(world), DiffDrive(),
                RobotState(Pose2D(sc.start.x, sc.start.y, sc.start.theta)))
    odom = Odometry(r_odom)
    odom.update(body.state.pose)
    pf = ParticleFilter(arena.static_map, ParticleFilterConfig(), laser.config, r_pf)
    pf.reset(body.state.pose)
    noise = LaserNoise(sigma_factor=0.2)
    k, tick, errs = 0, 0, []
    while k < len(path) - 1 and tick < 20 * 900:
        p = body.state.pose
        while k < len(path) - 1 and math.hypot(path[k][0] - p.x, path[k][1] - p.y) < 0.4:
            k += 1
        e = wrap_angle(math.atan2(path[k][1] - p.y, path[k][0] - p.x) - p.theta)
        v = 0.4 * max(0.0, math.cos(e)) ** 3 if abs(e) < 0.9 else 0.0
        body.step(Twist2D(v, 2.0 * e), 0.05)
        tick += 1
        o = odom.update(body.state.pose)
        if tick % 2 == 0:
            r = laser.scan(body.state.pose)
            q = body.state.pose
            if noise_everywhere or any(rg.contains(q.x, q.y) for rg in regions):
                r = noise.apply(r, r_noise, 0.02, 30.0)
            if pf.update(o, r):
                errs.append(pf.estimate().distance_to(body.state.pose))
    return float(np.mean(errs)), float(np.max(errs)), tick * 0.05


if __name__ == "__main__":
    main()
    if "--arena" in sys.argv:
        for label, everywhere in (("noise only in the laser_noise region", False),
                                  ("noise sigma 0.2 x range everywhere", True)):
            for seed in (0, 1):
                mean, worst, secs = arena_localisation(seed, everywhere)
                print(f"sim_maze A-B-A, {label}, seed {seed}: mean error {mean:.3f} m, "
                      f"max {worst:.3f} m over {secs:.0f} s")
