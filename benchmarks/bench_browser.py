"""Camera-view scene costs: wall rectangles from the static map, the wall mesh, the whole scene
(with a recording stand-in for viser) and one camera aim; plus the viser start-up when installed.

Plain script: prints the median wall time per call (ms).
Run from the repository root: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_browser.py``.
"""

from __future__ import annotations

import time
from functools import partial
from typing import Any

from timing import median_ms  # benchmarks/ is on sys.path when run as a script

from ocu_server.api.camera import (
    CameraConfig,
    CameraService,
    boxes_mesh,
    build_scene,
    camera_pose,
    wall_boxes,
    wall_rectangles,
)
from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D


class _Null:
    """Accepts every viser scene call and does nothing (isolates our own cost)."""

    def __init__(self) -> None:
        self.scene = self

    def __getattr__(self, name: str) -> Any:
        return lambda *a, **k: None


def main() -> None:
    cfg = CameraConfig()
    for name in ("training", "sim_maze", "usar_office"):
        arena = load_arena(name)
        occ = arena.static_map.occupied
        rects = wall_rectangles(occ)
        lo, hi = wall_boxes(arena.static_map, cfg.wall_height_m)
        v, f = boxes_mesh(lo, hi)
        print(f"{name:12s} {occ.shape[1]}x{occ.shape[0]} cells, {int(occ.sum())} occupied -> "
              f"{len(rects)} boxes, {len(v)} vertices, {len(f)} triangles")
        print(f"  wall_rectangles: {median_ms(partial(wall_rectangles, occ)):8.2f} ms")
        print(f"  boxes_mesh:      {median_ms(partial(boxes_mesh, lo, hi)):8.2f} ms")
        cost = median_ms(partial(build_scene, _Null(), arena, cfg))
        print(f"  build_scene:     {cost:8.2f} ms")
    pose = Pose2D(1.0, 2.0, 0.3)
    print(f"camera_pose:       {1000 * median_ms(lambda: camera_pose(pose, cfg), 1001):8.2f} us")
    try:
        import viser  # noqa: F401
    except ImportError:
        print("viser not installed: no start-up figure")
        return
    arena = load_arena("sim_maze")
    svc = CameraService(lambda sid: (arena, lambda: pose, lambda: True))
    t0 = time.perf_counter()
    svc.port_for("bench")
    print(f"viser start + scene (sim_maze): {1000 * (time.perf_counter() - t0):8.1f} ms")
    svc.close()


if __name__ == "__main__":
    main()
