"""The camera view's scene geometry and its REST hook (no browser needed).

Walls: the rectangles must tile the occupied cells exactly; meshes must be closed and outward;
the first-person camera must sit at the configured height, looking along the heading, pitched
down; signs must face away from their wall.
"""

from __future__ import annotations

import math
from typing import Any

import httpx
import numpy as np
import pytest
from browser_fixture import require_module
from fastapi.testclient import TestClient
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ocu_server.api.app import create_app
from ocu_server.api.camera import (
    CameraConfig,
    CameraService,
    _sign_quat,
    boxes_mesh,
    build_scene,
    camera_pose,
    facing_angle,
    hazard_sign_png,
    install_camera,
    wall_boxes,
    wall_rectangles,
    yaw_quat,
)
from ocu_server.api.settings import ServerSettings
from ocu_server.arena import load_arena
from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.geometry import Pose2D


def _paint(rects: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    out = np.zeros(shape, dtype=np.int32)
    for x0, y0, x1, y1 in rects:
        out[y0:y1, x0:x1] += 1
    return out


@settings(max_examples=60, deadline=None)
@given(arrays(np.bool_, st.tuples(st.integers(1, 24), st.integers(1, 24))))
def test_browser_wall_rectangles_tile_the_mask_exactly(mask: np.ndarray) -> None:
    rects = wall_rectangles(mask)
    cover = _paint(rects, mask.shape)
    assert np.array_equal(cover, mask.astype(np.int32))  # every cell once, nothing else
    assert np.all(rects[:, 2] > rects[:, 0]) and np.all(rects[:, 3] > rects[:, 1])


def test_browser_wall_rectangles_merge_rows() -> None:
    mask = np.zeros((10, 12), dtype=bool)
    mask[2:8, 3:5] = True   # a 6-row pillar: one rectangle
    mask[0, :] = True       # a full-width top row: one rectangle
    rects = wall_rectangles(mask)
    assert sorted(map(tuple, rects.tolist())) == [(0, 0, 12, 1), (3, 2, 5, 8)]
    assert wall_rectangles(np.zeros((3, 3), dtype=bool)).shape == (0, 4)


def _signed_volume(v: np.ndarray, f: np.ndarray) -> float:
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def test_browser_boxes_mesh_is_closed_and_outward() -> None:
    lo = np.array([[0.0, 0.0, 0.0], [2.0, -1.0, 0.0]])
    hi = np.array([[1.0, 0.5, 3.0], [2.2, 1.0, 0.6]])
    v, f = boxes_mesh(lo, hi)
    assert v.shape == (16, 3) and f.shape == (24, 3)
    # Divergence theorem: outward faces give the (positive) total volume.
    assert _signed_volume(v, f) == pytest.approx(1.0 * 0.5 * 3.0 + 0.2 * 2.0 * 0.6)
    # Closed: every edge is shared by exactly two faces, in opposite directions.
    edges = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    as_set = {tuple(e) for e in edges.tolist()}
    assert len(as_set) == len(edges)
    assert all((b, a) in as_set for a, b in as_set)


def test_browser_wall_boxes_follow_the_map_frame() -> None:
    data = np.zeros((4, 5), dtype=np.int8)
    data[1, 2:4] = 100  # row 1 = second row from the bottom (ROS order)
    data[3, 0] = -1     # unknown is not a wall
    m = OccupancyMap(data=data, resolution=0.5, origin_x=-1.0, origin_y=2.0)
    lo, hi = wall_boxes(m, 3.0)
    np.testing.assert_allclose(lo, [[0.0, 2.5, 0.0]])
    np.testing.assert_allclose(hi, [[1.0, 3.0, 3.0]])


@pytest.mark.parametrize("theta", [0.0, 1.0, -2.5, math.pi])
def test_browser_camera_pose_first_person(theta: float) -> None:
    cfg = CameraConfig()
    pos, look = camera_pose(Pose2D(1.0, -2.0, theta), cfg)
    assert pos[2] == pytest.approx(0.4)
    np.testing.assert_allclose(pos[:2], [1.0 + 0.12 * math.cos(theta),
                                         -2.0 + 0.12 * math.sin(theta)], atol=1e-12)
    d = look - pos
    assert np.linalg.norm(d) == pytest.approx(1.0)
    assert math.atan2(d[1], d[0]) == pytest.approx(math.remainder(theta, 2 * math.pi)
                                                   if abs(theta) < math.pi else math.pi, abs=1e-9)
    assert math.degrees(math.asin(-d[2])) == pytest.approx(cfg.pitch_deg)  # pitched down
    # 640 x 360 with a 60 deg horizontal field of view -> vertical tan(30 deg) * 360 / 640.
    assert math.tan(cfg.vfov_rad / 2) == pytest.approx(math.tan(math.radians(30)) * 360 / 640)


def test_browser_facing_angle_points_away_from_the_wall() -> None:
    data = np.zeros((40, 40), dtype=np.int8)
    data[:, :3] = 100  # a wall along the west edge
    m = OccupancyMap(data=data, resolution=0.05)
    yaw = facing_angle(m, 0.2, 1.0)  # just east of the wall
    assert abs(math.remainder(yaw - 0.0, 2 * math.pi)) <= 2 * math.pi / 32 + 1e-9


def _rot(q: tuple[float, float, float, float]) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    w, x, y, z = q
    return np.asarray(Rotation.from_quat([x, y, z, w]).as_matrix())


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.0])
def test_browser_sign_stands_upright_facing_yaw(yaw: float) -> None:
    r = _rot(_sign_quat(yaw))
    # viser image frame: x right, y down, the viewer looks along +z.
    np.testing.assert_allclose(r[:, 1], [0.0, 0.0, -1.0], atol=1e-9)
    np.testing.assert_allclose(r[:, 2], [-math.cos(yaw), -math.sin(yaw), 0.0], atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_browser_yaw_quat_matches_rotations() -> None:
    from scipy.spatial.transform import Rotation

    r = _rot(yaw_quat(0.3, -0.2, 0.5))
    expected = Rotation.from_euler("ZYX", [0.3, -0.2, 0.5]).as_matrix()
    np.testing.assert_allclose(r, expected, atol=1e-12)


def test_browser_hazard_signs_are_distinct_pngs() -> None:
    from io import BytesIO

    from PIL import Image

    imgs = [np.asarray(Image.open(BytesIO(hazard_sign_png(k))).convert("RGBA"))
            for k in ("radiation", "flammable", "biohazard")]
    radiation, flammable, biohazard = (img[..., :3].astype(int) for img in imgs)
    assert tuple(radiation[20, 20]) == (255, 220, 0)    # yellow field
    assert tuple(radiation[128, 128]) == (0, 0, 0)      # the trefoil's centre
    assert tuple(flammable[40, 128]) == (220, 30, 30)   # red diamond
    assert tuple(flammable[110, 128]) == (255, 255, 255)  # white flame
    assert tuple(biohazard[20, 20]) == (255, 140, 0)    # orange field
    assert imgs[1][4, 4, 3] == 0                        # outside the diamond: transparent


class _Recorder:
    """Stands in for ``viser.ViserServer``: records every scene call."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, str, dict[str, Any]]] = []
        self.scene = self

    def __getattr__(self, name: str) -> Any:
        def record(*args: Any, **kw: Any) -> None:
            self.calls.append((name, str(args[0]) if args else "", kw))
        return record


def test_browser_scene_has_every_arena_object() -> None:
    arena = load_arena("usar_office")
    rec = _Recorder()
    walls = build_scene(rec, arena, CameraConfig())
    names = [n for _, n, _ in rec.calls]
    assert walls > 10 and "/walls" in names and "/floor" in names
    sc = arena.scenario
    for ob in sc.obstacles:
        assert f"/obstacles/{ob.name}" in names
    for v in sc.victims:
        assert f"/victims/{v.name}/head" in names
    for h in sc.hazards:
        assert f"/hazards/{h.name}/sign" in names
    walls_mesh = next(c for c in rec.calls if c[1] == "/walls")
    assert walls_mesh[0] == "add_mesh_simple"


def test_browser_camera_endpoint_disabled_and_unknown_session() -> None:
    app = create_app(ServerSettings(log_level="warning", arena="training", mode="hi"))
    install_camera(app, enabled=False)
    with TestClient(app, base_url="http://127.0.0.1") as client:
        r = client.get("/api/sessions/default/camera")
        assert r.status_code == 200
        assert r.json() == {"enabled": False, "url": None, "port": None,
                            "reason": "camera disabled (--no-camera)", "clients": None}
        assert client.get("/api/sessions/nope/camera").status_code == 404


def test_browser_camera_service_serves_viser() -> None:
    require_module("viser", "robot camera view")
    arena = load_arena("training")
    pose = Pose2D(0.8, 0.6, 1.5708)
    svc = CameraService(lambda sid: (arena, lambda: pose, lambda: True) if sid == "s" else None)
    try:
        port = svc.port_for("s")
        assert port is not None and svc.port_for("s") == port  # started once
        assert svc.port_for("other") is None
        r = httpx.get(f"http://127.0.0.1:{port}/", timeout=10.0)
        assert r.status_code == 200 and "<html" in r.text.lower()
        assert svc.clients("s") == 0
    finally:
        svc.close()
