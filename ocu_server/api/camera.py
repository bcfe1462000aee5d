"""The robot camera view: a viser 3D scene of the arena, viewed first-person from the robot.

One viser server (its own port, bound to the OCU server's host) per watched session, started
lazily when the page asks ``GET /api/sessions/{id}/camera``. The scene is the *truth* the camera
would see: the static map's walls extruded to ``wall_height_m``, the scenario's unmapped
obstacles, victims and hazard signs. A background thread drives every connected viser client's
camera at ``rate_hz`` from the session's latest true pose: a camera ``height_m`` above the floor,
``forward_m`` ahead of the base centre, pitched down by ``pitch_deg``.

World frame: x right, y up (the map frame), z up out of the floor; metres, radians.
viser is an optional dependency: without it (or with ``enabled=False``) the endpoint answers 503
and the page shows the camera as off.
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
from fastapi import APIRouter, FastAPI, HTTPException, Request
from pydantic import BaseModel, ConfigDict, Field
from starlette.routing import Mount

from ocu_server.geometry import Pose2D

if TYPE_CHECKING:
    from ocu_server.arena.loader import Arena
    from ocu_server.arena.occupancy import OccupancyMap

log = logging.getLogger("ocu_server.api.camera")

PoseSource = Callable[[], Pose2D | None]
IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


class CameraConfig(BaseModel):
    """The simulated robot camera and the 3D scene (m, deg, Hz)."""

    model_config = ConfigDict(extra="forbid")

    height_m: float = Field(0.4, gt=0.0, le=3.0)  # camera above the floor (EMICS.md: ~0.4 m)
    forward_m: float = Field(0.12, ge=-0.5, le=0.5)  # ahead of the base centre, robot frame
    pitch_deg: float = Field(8.0, ge=-45.0, le=60.0)  # downwards tilt
    hfov_deg: float = Field(60.0, gt=10.0, lt=170.0)  # horizontal field of view (640 x 360)
    aspect: float = Field(640.0 / 360.0, gt=0.1, le=10.0)  # image width / height
    wall_height_m: float = Field(3.0, gt=0.0, le=20.0)
    obstacle_height_m: float = Field(0.6, gt=0.0, le=5.0)  # unmapped boxes
    rate_hz: float = Field(20.0, gt=0.0, le=120.0)  # camera updates per second
    max_servers: int = Field(4, ge=1, le=64)  # at most this many sessions with a camera
    # A view is released (its viser server stopped) once nobody has watched it for this long
    # (s); a view nobody ever connected to is released after ``connect_grace_s``.
    idle_release_s: float = Field(10.0, gt=0.0, le=3600.0)
    connect_grace_s: float = Field(60.0, gt=0.0, le=3600.0)
    first_port: int = Field(0, ge=0, le=65535)  # 0: any free port; else first_port + k

    @property
    def vfov_rad(self) -> float:
        """Vertical field of view (rad) from the horizontal one and the aspect ratio."""
        return 2.0 * math.atan(math.tan(math.radians(self.hfov_deg) / 2.0) / self.aspect)


# ---------------------------------------------------------------------------------- geometry
def wall_rectangles(mask: npt.NDArray[np.bool_]) -> IntArray:
    """Cover the True cells of a 2D mask with disjoint axis-aligned rectangles.

    Returns K x 4 int rows ``(ix0, iy0, ix1, iy1)`` (cell indices, end exclusive). Runs of True in
    each row are found with numpy; identical runs in consecutive rows are merged into one
    rectangle. Written by hand: neither scipy nor scikit-image decomposes a mask into boxes.
    """
    m = np.asarray(mask, dtype=bool)
    h, w = m.shape
    padded = np.zeros((h, w + 2), dtype=np.int8)
    padded[:, 1:-1] = m
    d = np.diff(padded, axis=1)
    rows_s, starts = np.nonzero(d == 1)
    rows_e, ends = np.nonzero(d == -1)  # same order as the starts (row-major, left to right)
    assert np.array_equal(rows_s, rows_e)
    out: list[tuple[int, int, int, int]] = []
    open_rects: dict[tuple[int, int], int] = {}  # (x0, x1) -> first row
    last_row: dict[tuple[int, int], int] = {}
    for r, x0, x1 in zip(rows_s.tolist(), starts.tolist(), ends.tolist(), strict=True):
        key = (x0, x1)
        if key in open_rects and last_row[key] == r - 1:
            last_row[key] = r
            continue
        if key in open_rects:
            out.append((x0, open_rects[key], x1, last_row[key] + 1))
        open_rects[key] = r
        last_row[key] = r
    for (x0, x1), r0 in open_rects.items():
        out.append((x0, r0, x1, last_row[(x0, x1)] + 1))
    return np.asarray(sorted(out), dtype=np.int64).reshape(-1, 4)


_BOX_CORNERS = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                         [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64)
_BOX_FACES = np.array([[0, 2, 1], [0, 3, 2],  # bottom (outward -z)
                       [4, 5, 6], [4, 6, 7],  # top
                       [0, 1, 5], [0, 5, 4],  # y = 0 side
                       [1, 2, 6], [1, 6, 5],  # x = 1 side
                       [2, 3, 7], [2, 7, 6],  # y = 1 side
                       [3, 0, 4], [3, 4, 7]], dtype=np.int64)  # x = 0 side


def boxes_mesh(lo: FloatArray, hi: FloatArray) -> tuple[FloatArray, IntArray]:
    """One triangle mesh (vertices V x 3, faces F x 3, outward CCW) of K axis-aligned boxes.

    ``lo`` / ``hi`` are K x 3 opposite corners (m).
    """
    lo = np.asarray(lo, dtype=np.float64).reshape(-1, 3)
    hi = np.asarray(hi, dtype=np.float64).reshape(-1, 3)
    k = len(lo)
    verts = lo[:, None, :] + _BOX_CORNERS[None, :, :] * (hi - lo)[:, None, :]
    faces = _BOX_FACES[None, :, :] + 8 * np.arange(k, dtype=np.int64)[:, None, None]
    return verts.reshape(-1, 3), faces.reshape(-1, 3)


def wall_boxes(static_map: OccupancyMap, height_m: float) -> tuple[FloatArray, FloatArray]:
    """The static map's occupied cells as K boxes (lo, hi corners; m) from the floor up."""
    rects = wall_rectangles(static_map.occupied)
    res = float(static_map.resolution)
    ox, oy = float(static_map.origin_x), float(static_map.origin_y)
    lo = np.column_stack([ox + rects[:, 0] * res, oy + rects[:, 1] * res,
                          np.zeros(len(rects))])
    hi = np.column_stack([ox + rects[:, 2] * res, oy + rects[:, 3] * res,
                          np.full(len(rects), height_m)])
    return lo, hi


def wall_seams(lo: FloatArray, hi: FloatArray, spacing: float,
               width: float = 0.02) -> FloatArray:
    """Thin vertical boxes (K x 6: lo xyz, hi xyz; m) on the outline of wall boxes every
    ``spacing`` m along x and y, slightly proud of the faces (seams between wall panels)."""
    out: list[list[float]] = []
    h = width / 2
    for (x0, y0, z0), (x1, y1, z1) in zip(lo.tolist(), hi.tolist(), strict=True):
        xs = np.arange(math.ceil(x0 / spacing) * spacing, x1, spacing)
        ys = np.arange(math.ceil(y0 / spacing) * spacing, y1, spacing)
        for x in xs.tolist():
            for y in (y0, y1):
                out.append([x - h, y - h, z0, x + h, y + h, z1])
        for y in ys.tolist():
            for x in (x0, x1):
                out.append([x - h, y - h, z0, x + h, y + h, z1])
    return np.asarray(out, dtype=np.float64).reshape(-1, 6)


def camera_pose(pose: Pose2D, cfg: CameraConfig) -> tuple[FloatArray, FloatArray]:
    """World position of the camera and the point it looks at (1 m ahead), both 3-vectors (m)."""
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    pos = np.array([pose.x + cfg.forward_m * c, pose.y + cfg.forward_m * s, cfg.height_m])
    p = math.radians(cfg.pitch_deg)
    look = pos + np.array([c * math.cos(p), s * math.cos(p), -math.sin(p)])
    return pos, look


def facing_angle(static_map: OccupancyMap, x: float, y: float, reach_m: float = 1.5) -> float:
    """Heading (rad) from (x, y) pointing away from the nearest wall (free/unknown = open).

    Rays in 32 directions find the first non-free cell within ``reach_m``; the result is the
    opposite of the closest hit (or the most open ray when nothing is within reach). Used to
    turn wall-mounted signs and victims towards the room.
    """
    angles = np.linspace(-math.pi, math.pi, 32, endpoint=False)
    steps = np.arange(1, max(2, int(reach_m / static_map.resolution))) * static_map.resolution
    xs = x + np.cos(angles)[:, None] * steps[None, :]
    ys = y + np.sin(angles)[:, None] * steps[None, :]
    ix, iy = static_map.world_to_cell(xs, ys)
    ix = np.clip(ix, 0, static_map.width - 1)
    iy = np.clip(iy, 0, static_map.height - 1)
    blocked = static_map.data[iy, ix] != 0
    # Index of the first blocked cell along each ray (len(steps) when none).
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(steps))
    if int(first.min()) >= len(steps):
        return 0.0
    return float(math.remainder(float(angles[int(np.argmin(first))]) + math.pi, 2 * math.pi))


def yaw_quat(yaw: float, pitch: float = 0.0,
             roll: float = 0.0) -> tuple[float, float, float, float]:
    """Quaternion (w, x, y, z) of R = Rz(yaw) Ry(pitch) Rx(roll) (rad)."""
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def hazard_sign_png(kind: str, size: int = 256) -> bytes:
    """A recognisable hazard sign as a PNG: radiation (yellow trefoil), flammable (red diamond
    with a flame), biohazard (orange with three rings)."""
    from PIL import Image, ImageDraw

    img = Image.new("RGBA", (size, size), (0, 0, 0, 0))
    d = ImageDraw.Draw(img)
    c = size / 2
    if kind == "flammable":
        diamond = [(c, 4), (size - 4, c), (c, size - 4), (4, c)]
        d.polygon(diamond, fill=(220, 30, 30, 255), outline=(255, 255, 255, 255), width=8)
        flame = [(c, size * 0.22), (c + size * 0.16, size * 0.5), (c + size * 0.12, size * 0.68),
                 (c, size * 0.74), (c - size * 0.12, size * 0.68), (c - size * 0.16, size * 0.5)]
        d.polygon(flame, fill=(255, 255, 255, 255))
        d.text((c - size * 0.2, size * 0.78), "FLAMMABLE", fill=(255, 255, 255, 255))
    elif kind == "biohazard":
        d.rectangle([4, 4, size - 4, size - 4], fill=(255, 140, 0, 255),
                    outline=(0, 0, 0, 255), width=8)
        r = size * 0.17
        for k in range(3):
            a = math.pi / 2 + k * 2 * math.pi / 3
            px, py = c + 0.16 * size * math.cos(a), c - 0.16 * size * math.sin(a)
            d.ellipse([px - r, py - r, px + r, py + r], outline=(0, 0, 0, 255), width=12)
        d.ellipse([c - 14, c - 14, c + 14, c + 14], fill=(0, 0, 0, 255))
    else:  # radiation: black trefoil on yellow
        d.rectangle([4, 4, size - 4, size - 4], fill=(255, 220, 0, 255),
                    outline=(0, 0, 0, 255), width=8)
        r = size * 0.38
        for k in range(3):
            start = -90 - 30 + k * 120
            d.pieslice([c - r, c - r, c + r, c + r], start, start + 60, fill=(0, 0, 0, 255))
        d.ellipse([c - r * 0.3, c - r * 0.3, c + r * 0.3, c + r * 0.3], fill=(255, 220, 0, 255))
        d.ellipse([c - r * 0.2, c - r * 0.2, c + r * 0.2, c + r * 0.2], fill=(0, 0, 0, 255))
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


# ---------------------------------------------------------------------------------- viser
def free_port(host: str) -> int:
    """A currently free TCP port on ``host``."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind((host.strip("[]"), 0))
        port: int = s.getsockname()[1]
        return port


def build_scene(server: Any, arena: Arena, cfg: CameraConfig) -> int:
    """Add the arena to a ``viser.ViserServer`` scene; returns the number of wall boxes."""
    from PIL import Image

    scene = server.scene
    scene.set_up_direction("+z")
    sm = arena.static_map
    x0, y0 = float(sm.origin_x), float(sm.origin_y)
    w_m, h_m = float(sm.width * sm.resolution), float(sm.height * sm.resolution)
    floor_v, floor_f = boxes_mesh(np.array([[x0, y0, -0.02]]), np.array([[x0 + w_m, y0 + h_m,
                                                                             0.0]]))
    scene.add_mesh_simple("/floor", floor_v, floor_f, color=(118, 122, 128), flat_shading=True,
                          cast_shadow=False)
    scene.add_grid("/floor_grid", width=w_m, height=h_m, plane="xy", cell_size=0.5,
                   section_size=2.0, cell_color=(78, 82, 88), section_color=(40, 44, 50),
                   position=(x0 + w_m / 2, y0 + h_m / 2, 0.002), shadow_opacity=0.0)
    lo, hi = wall_boxes(sm, cfg.wall_height_m)
    if len(lo):
        v, f = boxes_mesh(lo, hi)
        scene.add_mesh_simple("/walls", v, f, color=(214, 208, 196), flat_shading=True)
        # A dark skirting board and a band at the camera's height: with flat shading a wall
        # seen up close is one uniform colour and the view looks broken; these lines give the
        # operator the wall's base (distance) and the horizon.
        # The robot can start 0.7 m from a wall, seeing nothing else: vertical seams every
        # 0.5 m and a rail at 0.3 m (inside the camera's view at any distance) keep it legible.
        pad = np.array([0.012, 0.012, 0.0])
        for name, z0, z1, colour in (("/walls_skirting", 0.0, 0.1, (58, 60, 66)),
                                     ("/walls_rail", 0.28, 0.32, (120, 112, 100))):
            blo = np.column_stack([lo[:, :2], np.full(len(lo), z0)]) - pad
            bhi = np.column_stack([hi[:, :2], np.full(len(hi), z1)]) + pad
            v, f = boxes_mesh(blo, bhi)
            scene.add_mesh_simple(name, v, f, color=colour, flat_shading=True,
                                  cast_shadow=False)
        seams = wall_seams(lo, hi, 0.5)
        if len(seams):
            v, f = boxes_mesh(seams[:, :3], seams[:, 3:])
            scene.add_mesh_simple("/walls_seams", v, f, color=(140, 134, 122), flat_shading=True,
                                  cast_shadow=False)
    sc = arena.scenario
    for ob in sc.obstacles:
        bx0, by0, bx1, by1 = ob.bbox
        v, f = boxes_mesh(np.array([[bx0, by0, 0.0]]),
                          np.array([[bx1, by1, cfg.obstacle_height_m]]))
        scene.add_mesh_simple(f"/obstacles/{ob.name}", v, f, color=(176, 124, 70),
                              flat_shading=True)
    for i, vic in enumerate(sc.victims):
        name = vic.name or f"victim_{i}"
        base = f"/victims/{name}"
        yaw = facing_angle(sm, vic.x, vic.y)
        scene.add_frame(base, show_axes=False, position=(vic.x, vic.y, 0.0), wxyz=yaw_quat(yaw))
        skin, cloth = (224, 172, 120), (40, 110, 200)
        if vic.status == "alive":  # sitting up, one arm raised
            scene.add_cylinder(f"{base}/torso", radius=0.13, height=0.5, color=cloth,
                               position=(0.0, 0.0, 0.25))
            scene.add_icosphere(f"{base}/head", radius=0.11, color=skin, position=(0.0, 0.0, 0.62))
            scene.add_cylinder(f"{base}/arm", radius=0.04, height=0.4, color=cloth,
                               position=(0.0, 0.24, 0.6), wxyz=yaw_quat(0.0, 0.0, -0.6))
            scene.add_box(f"{base}/legs", color=(50, 50, 60), dimensions=(0.6, 0.26, 0.12),
                          position=(0.3, 0.0, 0.06))
        else:  # lying flat
            scene.add_cylinder(f"{base}/torso", radius=0.13, height=0.6, color=(120, 120, 120),
                               position=(0.0, 0.0, 0.13), wxyz=yaw_quat(0.0, math.pi / 2))
            scene.add_icosphere(f"{base}/head", radius=0.11, color=(200, 200, 190),
                                position=(-0.42, 0.0, 0.11))
            scene.add_box(f"{base}/legs", color=(50, 50, 60), dimensions=(0.6, 0.26, 0.12),
                          position=(0.6, 0.0, 0.06))
    for i, hz in enumerate(sc.hazards):
        name = hz.name or f"hazard_{i}"
        yaw = facing_angle(sm, hz.x, hz.y)
        img = np.asarray(Image.open(io.BytesIO(hazard_sign_png(hz.kind))).convert("RGBA"))
        # A post with the sign at the camera's height, facing away from its wall.
        scene.add_cylinder(f"/hazards/{name}/post", radius=0.02, height=0.5, color=(60, 60, 60),
                           position=(hz.x, hz.y, 0.25))
        # add_image puts the picture in the local x-y plane facing +z: rotate so that it
        # stands upright and faces ``yaw``.
        quat = _sign_quat(yaw)
        scene.add_image(f"/hazards/{name}/sign", img, render_width=0.4, render_height=0.4,
                        position=(hz.x + 0.03 * math.cos(yaw), hz.y + 0.03 * math.sin(yaw), 0.6),
                        wxyz=quat)
    for name, wp in sc.waypoints.items():
        scene.add_cylinder(f"/waypoints/{name}", radius=0.18, height=0.01, color=(40, 140, 255),
                           position=(wp.x, wp.y, 0.006), opacity=0.7, cast_shadow=False)
    scene.configure_default_lights(enabled=True, cast_shadow=False)
    return len(lo)


def _sign_quat(yaw: float) -> tuple[float, float, float, float]:
    """Rotation that stands a viser image upright, its front facing the world heading ``yaw``.

    viser draws an image in its local frame with x = image right, y = image down and the front
    seen by a viewer looking along +z (OpenCV camera convention).
    """
    fx, fy = math.cos(yaw), math.sin(yaw)
    right = np.array([-fy, fx, 0.0])  # the viewer's right, looking at the sign along -facing
    down = np.array([0.0, 0.0, -1.0])
    into = np.array([-fx, -fy, 0.0])  # the viewer's line of sight
    return _quat_from_matrix(np.column_stack([right, down, into]))


def _quat_from_matrix(r: FloatArray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a proper rotation matrix (Shepperd's method)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    return float(w), float(x), float(y), float(z)


@dataclass
class _Camera:
    """One running viser server and the thread that drives its clients' cameras."""

    session_id: str
    server: Any
    port: int
    thread: threading.Thread
    stop: threading.Event
    walls: int


class CameraService:
    """Starts (lazily) and stops the per-session viser camera servers.

    ``sessions`` maps a session id to ``(arena, pose_source, alive)``: a callable giving the
    latest true pose (or None) and one telling whether the session still exists.
    """

    def __init__(self, lookup: Callable[[str], tuple[Arena, PoseSource, Callable[[], bool]]
                                          | None],
                 host: str = "127.0.0.1", config: CameraConfig | None = None) -> None:
        self.lookup = lookup
        self.host = host
        self.config = config or CameraConfig()
        self._cams: dict[str, _Camera] = {}
        self._lock = threading.Lock()

    def port_for(self, session_id: str) -> int | None:
        """The viser port of a session, starting its server if needed (blocking, seconds).

        None when the session is unknown. Raises RuntimeError when viser is missing or the
        server limit is reached.
        """
        with self._lock:
            for sid in [k for k, c in self._cams.items() if not c.thread.is_alive()]:
                del self._cams[sid]  # its session ended; the thread stopped its server
            cam = self._cams.get(session_id)
            if cam is not None:
                return cam.port
            found = self.lookup(session_id)
            if found is None:
                return None
            if len(self._cams) >= self.config.max_servers:
                n = self.config.max_servers
                raise RuntimeError(
                    f"all {n} robot-camera views of this server are in use by other sessions; "
                    "one is freed when its last viewer closes it (the limit is the server "
                    "setting camera_max_views, ocu-sim serve --camera-max-views)")
            cam = self._start(session_id, *found)
            self._cams[session_id] = cam
            return cam.port

    def _start(self, session_id: str, arena: Arena, pose_source: PoseSource,
               alive: Callable[[], bool]) -> _Camera:
        try:
            import viser
        except ImportError as exc:  # optional dependency
            raise RuntimeError("the camera view needs the 'viser' package") from exc
        host = self.host.strip("[]")
        if self.config.first_port:  # fixed ports (e.g. published by a container)
            used = {c.port for c in self._cams.values()}
            port = next(p for p in range(self.config.first_port, 65536) if p not in used)
        else:
            port = free_port(host)
        # viser prints a banner unconditionally; the OCU server logs the port instead.
        with contextlib.redirect_stdout(io.StringIO()):
            server = viser.ViserServer(host=host, port=port, verbose=False,
                                       label="robot camera")
        server.gui.configure_theme(dark_mode=True, show_logo=False, show_share_button=False)
        # The camera is a view, not a tool: tuck viser's control panel away (a small bar in the
        # bottom-right corner).
        server.gui.main_panel.float(x=-4, y=-4)
        server.gui.main_panel.minimize()
        walls = build_scene(server, arena, self.config)
        cfg = self.config
        # A new viewer's very first frame is already the robot's view (not viser's default
        # overview from (3, 3, 3)), before the first per-client aim arrives.
        first = pose_source()
        if first is None:
            st = arena.scenario.start
            first = Pose2D(float(st.x), float(st.y), float(st.theta))
        pos, look = camera_pose(first, cfg)
        try:
            server.initial_camera.position = pos
            server.initial_camera.look_at = look
            server.initial_camera.up = (0.0, 0.0, 1.0)
            server.initial_camera.fov = cfg.vfov_rad
        except AttributeError:  # an older viser without initial_camera
            log.debug("viser has no initial_camera", exc_info=True)

        @server.on_client_connect
        def _on_connect(client: Any) -> None:
            client.camera.fov = cfg.vfov_rad
            client.camera.near = 0.05
            client.camera.far = 200.0
            client.camera.up_direction = (0.0, 0.0, 1.0)
            pose = pose_source()
            if pose is not None:
                _aim(client, pose, cfg)

        stop = threading.Event()
        thread = threading.Thread(target=self._drive, args=(server, pose_source, alive, stop),
                                  name=f"ocu-camera-{session_id}", daemon=True)
        thread.start()
        log.info("camera view of session %s on port %d (%d wall boxes)", session_id,
                 server.get_port(), walls)
        return _Camera(session_id, server, int(server.get_port()), thread, stop, walls)

    def _drive(self, server: Any, pose_source: PoseSource, alive: Callable[[], bool],
               stop: threading.Event) -> None:
        """Aim every client's camera at the robot's view, ``rate_hz`` times a second; stop the
        server when the session ends or nobody watches (``idle_release_s``)."""
        period = 1.0 / self.config.rate_hz
        next_t = time.monotonic()
        idle_since = next_t
        idle_limit = self.config.connect_grace_s  # until the first viewer connects
        while not stop.is_set():
            if not alive():
                break
            clients = list(server.get_clients().values())
            now = time.monotonic()
            if clients:
                idle_since = now
                idle_limit = self.config.idle_release_s
            elif now - idle_since > idle_limit:
                log.info("camera view released: no viewer for %.0f s", now - idle_since)
                break
            pose = pose_source()
            if pose is not None:
                for client in clients:
                    try:
                        _aim(client, pose, self.config)
                    except Exception:  # a client that just left; the next round skips it
                        log.debug("camera update failed", exc_info=True)
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))
        try:
            server.stop()
        except Exception:
            log.debug("viser stop failed", exc_info=True)

    def clients(self, session_id: str) -> int:
        """Connected viser clients of a session's camera (0 when not started)."""
        cam = self._cams.get(session_id)
        if cam is None or not cam.thread.is_alive():
            return 0
        return len(cam.server.get_clients())

    def port_if_running(self, session_id: str) -> int | None:
        """The viser port of a running view (never starts one)."""
        cam = self._cams.get(session_id)
        return cam.port if cam is not None and cam.thread.is_alive() else None

    def running(self, session_id: str) -> bool:
        """Whether the session's viser server is up (it stops when nobody watches)."""
        cam = self._cams.get(session_id)
        return cam is not None and cam.thread.is_alive()

    def close(self, session_id: str | None = None) -> None:
        """Stop one session's camera, or all of them."""
        with self._lock:
            ids = [session_id] if session_id is not None else list(self._cams)
            cams = [self._cams.pop(i) for i in ids if i in self._cams]
        for cam in cams:
            cam.stop.set()
            cam.thread.join(timeout=5.0)


def _aim(client: Any, pose: Pose2D, cfg: CameraConfig) -> None:
    pos, look = camera_pose(pose, cfg)
    with client.atomic():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = pos
        client.camera.look_at = look


# ---------------------------------------------------------------------------------- REST hook
router = APIRouter(prefix="/api")


class CameraInfo(BaseModel):
    """Where the page's camera iframe connects (``url``) or why there is none."""

    enabled: bool
    url: str | None = None
    port: int | None = None
    reason: str | None = None
    clients: int | None = None  # viewers connected to the viser server now


@router.get("/sessions/{session_id}/camera")
async def session_camera(request: Request, session_id: str, start: bool = True) -> CameraInfo:
    """The camera view of a session (started on first request); 404 unknown session.

    ``start=false`` only reports (``clients``; ``enabled`` false when no server runs), so a
    page can check that its view is still connected without restarting a released one."""
    service: CameraService | None = getattr(request.app.state, "camera", None)
    manager = request.app.state.manager
    if manager.get(session_id) is None:
        raise HTTPException(404, f"no session {session_id!r}")
    if service is None:
        reason = getattr(request.app.state, "camera_off_reason", "camera disabled")
        return CameraInfo(enabled=False, reason=reason)
    if not start:
        if not service.running(session_id):
            return CameraInfo(enabled=False, reason="camera view not running", clients=0)
        return CameraInfo(enabled=True, port=service.port_if_running(session_id),
                          clients=service.clients(session_id))
    try:
        port = await asyncio.to_thread(service.port_for, session_id)
    except RuntimeError as exc:
        return CameraInfo(enabled=False, reason=str(exc))
    if port is None:
        raise HTTPException(404, f"no session {session_id!r}")
    host = request.url.hostname or "127.0.0.1"
    if ":" in host:
        host = f"[{host}]"
    return CameraInfo(enabled=True, url=f"{request.url.scheme}://{host}:{port}/", port=port,
                      clients=service.clients(session_id))


def manager_lookup(manager: Any) -> Callable[[str], tuple[Arena, PoseSource, Callable[[], bool]]
                                             | None]:
    """Adapt a ``SessionManager`` to :class:`CameraService` (reads ``Session.latest.pose``)."""

    def lookup(session_id: str) -> tuple[Arena, PoseSource, Callable[[], bool]] | None:
        session = manager.get(session_id)
        if session is None:
            return None

        def pose() -> Pose2D | None:
            latest = session.latest
            return None if latest is None else latest.pose

        def alive() -> bool:
            return manager.get(session_id) is session and not session.closed

        return session.arena, pose, alive

    return lookup


def install_camera(app: FastAPI, enabled: bool = True, host: str | None = None,
                   config: CameraConfig | None = None) -> CameraService | None:
    """Add ``GET /api/sessions/{id}/camera`` to ``app`` (ahead of the static UI mount) and, when
    ``enabled``, a :class:`CameraService` as ``app.state.camera``. Call :func:`close_camera` at
    shutdown."""
    routes = list(router.routes)
    app.router.routes[:] = [r for r in app.router.routes if r not in routes]
    mount_at = next((i for i, r in enumerate(app.router.routes) if isinstance(r, Mount)),
                    len(app.router.routes))
    app.router.routes[mount_at:mount_at] = routes
    app.openapi_schema = None
    if not enabled:
        app.state.camera = None
        app.state.camera_off_reason = "camera disabled (--no-camera)"
        return None
    if host is None:
        settings = getattr(app.state, "settings", None)
        host = str(getattr(settings, "host", "127.0.0.1"))
    if host in ("0.0.0.0", "", "::"):
        host = host or "127.0.0.1"
    service = CameraService(manager_lookup(app.state.manager), host=host, config=config)
    app.state.camera = service
    return service


def close_camera(app: FastAPI) -> None:
    """Stop every camera server of ``app`` (safe when none was installed)."""
    service: CameraService | None = getattr(app.state, "camera", None)
    if service is not None:
        service.close()
