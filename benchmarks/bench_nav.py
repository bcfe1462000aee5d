"""Navigation benchmark: median per-call cost (ms) of the nav stack on a sim_maze-sized map.

Run: ``.venv/bin/python benchmarks/bench_nav.py``. Prints one line per measured call.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.nav.costmap import CostmapConfig, LocalCostmap, StaticCostmap
from ocu_server.nav.dwa import DwaPlanner
from ocu_server.nav.global_planner import GlobalPlanner
from ocu_server.nav.navigator import Navigator, autonomy_config, expert_config

RES = 0.025
ANGLES = np.deg2rad(np.arange(-135.0, 135.0 + 1e-9, 0.25))  # 1081 beams
MOUNT = Pose2D(-0.15, 0.0, 0.0)


def maze() -> OccupancyMap:
    """A 10.75 x 13.5 m (430 x 540 cells) maze with sim_maze-like horizontal walls."""
    data = np.zeros((540, 430), dtype=np.int8)
    m = OccupancyMap(data, RES)

    def wall(x0: float, y0: float, x1: float, y1: float) -> None:
        m.data[round(y0 / RES):round(y1 / RES), round(x0 / RES):round(x1 / RES)] = 100

    for r in [(0, 0, 10.75, 0.1), (0, 13.4, 10.75, 13.5), (0, 0, 0.1, 13.5),
              (10.65, 0, 10.75, 13.5), (0, 11.0, 8.9, 11.1), (1.9, 8.6, 10.75, 8.7),
              (0, 5.4, 8.9, 5.5), (1.9, 2.6, 10.75, 2.7), (4.0, 5.5, 4.1, 7.0),
              (6.0, 9.5, 6.6, 10.1), (3.0, 1.0, 3.5, 1.5)]:
        wall(*r)
    return m


def raycast(world: OccupancyMap, pose: Pose2D) -> npt.NDArray[np.float64]:
    lp = pose.compose(MOUNT.x, MOUNT.y, MOUNT.theta)
    r = np.arange(0.02, 4.2, 0.7 * RES)
    a = lp.theta + ANGLES
    ix, iy = world.world_to_cell(lp.x + np.cos(a)[:, None] * r, lp.y + np.sin(a)[:, None] * r)
    ok = world.in_bounds(ix, iy)
    occ = np.zeros(ix.shape, dtype=np.bool_)
    occ[ok] = world.data[iy[ok], ix[ok]] == 100
    return np.where(occ.any(axis=1), r[np.argmax(occ, axis=1)], 30.0)


def median_ms(fn: Callable[[], object], n: int) -> float:
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(samples)


def step(pose: Pose2D, v: float, w: float, cmd: Twist2D, dt: float = 0.1
         ) -> tuple[Pose2D, float, float]:
    v += float(np.clip(cmd.v - v, -0.1, 0.05))
    w += float(np.clip(cmd.w - w, -0.2, 0.2))
    th = pose.theta + w * dt
    if abs(w) < 1e-9:
        return Pose2D(pose.x + v * dt * math.cos(th), pose.y + v * dt * math.sin(th), th), v, w
    return Pose2D(pose.x + v / w * (math.sin(th) - math.sin(pose.theta)),
                  pose.y - v / w * (math.cos(th) - math.cos(pose.theta)), th), v, w


def closed_loop(nav: Navigator, world: OccupancyMap, laser: bool, ticks: int) -> list[float]:
    start, goal = Pose2D(0.8, 0.8, 0.0), Pose2D(0.8, 12.5, math.pi / 2)
    nav.set_goal(goal, start)
    pose, v, w = start, 0.0, 0.0
    out = []
    for k in range(ticks):
        scan = (raycast(world, pose), ANGLES, MOUNT) if laser else None
        t0 = time.perf_counter()
        cmd = nav.update(0.1 * k, pose, v, w, scan)
        out.append(time.perf_counter() - t0)
        if nav.status != "active":
            break
        pose, v, w = step(pose, v, w, cmd)
    print(f"  ({'autonomy' if laser else 'expert'} loop: {len(out)} ticks, status "
          f"{nav.status}, final pose ({pose.x:.2f}, {pose.y:.2f}))")
    return out


def main() -> None:
    world = maze()
    print(f"map {world.width} x {world.height} cells at {RES} m")
    cm_holder: list[StaticCostmap] = []
    print(f"StaticCostmap.from_map            {median_ms(lambda: cm_holder.append(StaticCostmap.from_map(world)), 5):7.2f} ms")  # noqa: E501
    cm = cm_holder[-1]
    gp = GlobalPlanner(cm)
    print(f"GlobalPlanner.set_goal (0.05 m)   {median_ms(lambda: gp.set_goal(0.8, 12.5), 10):7.2f} ms")  # noqa: E501

    def fresh() -> None:
        gp._cache = None
        gp.plan(0.8, 0.8)

    print(f"GlobalPlanner.plan (fresh, ~40 m) {median_ms(fresh, 20):7.2f} ms")
    path = gp.plan(0.8, 0.8)
    assert path is not None
    starts = path[5:400:4] + np.array([0.02, -0.02])
    it = iter(starts)
    print(f"GlobalPlanner.plan (re-extract)   "
          f"{median_ms(lambda: gp.plan(*map(float, next(it))), len(starts)):7.2f} ms")

    dwa = DwaPlanner()
    poses = [Pose2D(float(x), float(y), math.atan2(float(b[1] - y), float(b[0] - x)))
             for (x, y), b in zip(path[10:300:10], path[14:304:10], strict=True)]
    pi = iter(poses)
    print(f"DwaPlanner.compute (static map)   "
          f"{median_ms(lambda: dwa.compute(next(pi), 0.3, 0.0, path, cm), len(poses)):7.2f} ms")

    local = LocalCostmap(CostmapConfig(), cm)
    scans = [(p, raycast(world, p)) for p in poses]
    si = iter(scans)
    print(f"LocalCostmap.update (1081 beams)  "
          f"{median_ms(lambda: local.update(*next(si), ANGLES, MOUNT), len(scans)):7.2f} ms")

    exp = closed_loop(Navigator(world, expert_config()), world, False, 1200)
    print(f"expert Navigator.update tick      {1e3 * statistics.median(exp):7.2f} ms "
          f"(p95 {1e3 * float(np.percentile(exp, 95)):.2f}, max {1e3 * max(exp):.2f})")
    aut = closed_loop(Navigator(world, autonomy_config()), world, True, 1200)
    print(f"autonomy Navigator.update tick    {1e3 * statistics.median(aut):7.2f} ms "
          f"(p95 {1e3 * float(np.percentile(aut, 95)):.2f}, max {1e3 * max(aut):.2f}; "
          "includes the local costmap update)")


if __name__ == "__main__":
    main()
