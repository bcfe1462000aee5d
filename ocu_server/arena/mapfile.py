"""ROS ``map_server`` map files (YAML + PGM/PNG image) to and from :class:`OccupancyMap`.

Reading follows ROS 1 ``map_server`` (``image_loader.cpp``) exactly:

* required keys ``image`` (path relative to the YAML file, or absolute), ``resolution`` (m/cell),
  ``origin`` ``[x, y, yaw]`` (m, m, rad: the lower-left corner of the image in the world frame),
  ``negate`` (0/1), ``occupied_thresh``, ``free_thresh``; optional ``mode`` (default
  ``trinary``). Other keys are ignored, like map_server does.
* per pixel, ``avg`` = mean over the image channels (in trinary mode the alpha channel is
  averaged in too, a map_server quirk kept on purpose); with ``negate`` ``avg = 255 - avg``;
  ``p = (255 - avg) / 255``; ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0, otherwise
  -1 (trinary) or ``1 + 98 (p - free) / (occ - free)`` truncated (scale; -1 when alpha is 0).
* image row 0 is the top of the map; grid row 0 is the bottom (the image is flipped).
* ``mode: raw`` follows Nav2 (``map_io.cpp``): the cell is the rounded mean of the colour
  channels (alpha and ``negate`` ignored) when it is 0..100, else unknown (-1). (ROS 1 stores any
  byte and so produces values outside -1..100 that no planner reads; we do not.)
* ``scale_rounding: ros1 | nav2`` (an ocu-sim key, default ``ros1``; ignored by ROS): the
  scale-mode grading of ROS 1 (above) or of Nav2: a pixel that is not fully opaque is unknown,
  an RGB(A) image's alpha is its real alpha (ROS 1 takes the last channel), and the grade is
  ``rint(100 (p - free) / (occ - free))`` (round half to even).
* a non-zero origin yaw (ROS 1 and Nav2 accept it) is honoured by resampling: the whole ocu-sim
  stack (planners, laser, costmaps) works on axis-aligned grids, so the rotated grid is
  resampled on load onto an axis-aligned grid of the same resolution covering it, nearest
  neighbour (each new cell takes the source cell under its centre; outside the source:
  unknown), and a warning says so. A multiple of 90 degrees is lossless.

Writing (:func:`save_map_yaml`) follows ``map_saver``: P5 PGM with occupied 0, free 254,
unknown 205 and thresholds 0.65 / 0.196, so a save/load round trip is exact.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ocu_server.arena.errors import ArenaError
from ocu_server.arena.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from ocu_server.arena.yamlio import load_yaml_mapping

__all__ = ["MapFileWarning", "load_map_yaml", "read_map_image", "rotate_grid", "save_map_yaml",
           "trinary_from_image"]

_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale", "raw")
_SCALE_ROUNDINGS = ("ros1", "nav2")


class MapFileWarning(UserWarning):
    """A map file was loaded with a change (e.g. a rotated origin resampled)."""


def _number(path: Path, key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ArenaError(path, key, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ArenaError(path, key, f"must be finite, got {value!r}")
    return v


def read_map_image(image_path: Path, yaml_path: Path | None = None) -> npt.NDArray[np.float64]:
    """Pixel values of a map image as ``(H, W, C)`` float64 in 0..255, image row 0 = top.

    PGM (P5 binary and P2 plain, 8 or 16 bit; 16-bit samples are rescaled to 0..255), PNG and
    anything else Pillow reads. Palette and 1-bit images are expanded to grey/RGB(A).
    """
    from PIL import Image, UnidentifiedImageError

    where = yaml_path if yaml_path is not None else image_path
    if not image_path.is_file():
        raise ArenaError(where, "image", f"image file not found: {image_path}")
    try:
        with Image.open(image_path) as img:
            img.load()
            mode = img.mode
            if mode in ("I;16", "I;16B", "I;16L", "I"):
                # Pillow scales 16-bit PGM (any maxval > 255) and PNG samples to 0..65535
                arr = np.asarray(img, dtype=np.float64) * (255.0 / 65535.0)
            elif mode in ("L", "LA", "RGB", "RGBA"):
                arr = np.asarray(img, dtype=np.float64)
            elif mode == "1":
                arr = np.asarray(img.convert("L"), dtype=np.float64)
            elif mode in ("P", "PA"):
                has_alpha = "transparency" in img.info or mode == "PA"
                arr = np.asarray(img.convert("RGBA" if has_alpha else "RGB"), dtype=np.float64)
            else:
                arr = np.asarray(img.convert("RGB"), dtype=np.float64)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError) as exc:
        raise ArenaError(where, "image", f"cannot read image {image_path.name}: {exc}") from None
    if arr.ndim == 2:
        arr = arr[:, :, None]
    if arr.ndim != 3 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ArenaError(where, "image", f"unexpected image shape {arr.shape}")
    return arr


def trinary_from_image(pixels: npt.NDArray[np.float64], *, negate: bool, occupied_thresh: float,
                       free_thresh: float, mode: str = "trinary",
                       scale_rounding: str = "ros1") -> npt.NDArray[np.int8]:
    """map_server's pixel -> cell rule on an ``(H, W, C)`` image (row 0 = top); ``mode``
    trinary, scale (graded as ``scale_rounding``: ros1 or nav2) or raw (Nav2's rule).

    Returns the grid in OccupancyGrid order (row 0 = bottom).
    """
    n_channels = pixels.shape[2]
    has_alpha = n_channels in (2, 4)
    if mode == "raw":
        colour = pixels[:, :, :n_channels - 1] if has_alpha else pixels
        raw = np.round(colour.mean(axis=2))
        cells = np.where((raw >= 0) & (raw <= 100), raw, -1).astype(np.int8)
        return np.ascontiguousarray(cells[::-1])
    if mode == "scale" and scale_rounding == "nav2":
        colour = pixels[:, :, :n_channels - 1] if has_alpha else pixels
        shade = colour.mean(axis=2) / 255.0
        p = shade if negate else 1.0 - shade
        opaque = pixels[:, :, -1] >= 255.0 if has_alpha else np.ones(shade.shape, bool)
        grade = np.rint((p - free_thresh) / (occupied_thresh - free_thresh) * 100.0)
        cells = np.clip(grade, 0, 100).astype(np.int8)
        cells[p > occupied_thresh] = OCCUPIED
        cells[p < free_thresh] = FREE
        cells[~opaque] = UNKNOWN
        return np.ascontiguousarray(cells[::-1])
    # map_server averages alpha in trinary mode; in scale mode it excludes it.
    avg_channels = n_channels if (mode == "trinary" or not has_alpha) else n_channels - 1
    avg = pixels[:, :, :avg_channels].sum(axis=2) / float(avg_channels)
    if negate:
        avg = 255.0 - avg
    occ = (255.0 - avg) / 255.0
    out = np.full(avg.shape, UNKNOWN, dtype=np.int8)
    if mode == "scale":
        # map_server takes the last channel as alpha whenever there is more than one channel
        # (so the blue of an RGB image); a grey image counts as opaque.
        alpha = pixels[:, :, -1] if n_channels > 1 else np.full(avg.shape, 255.0)
        ratio = (occ - free_thresh) / (occupied_thresh - free_thresh)
        mid = (1.0 + 98.0 * ratio).astype(np.int64)  # C++ double -> int truncation
        graded = (alpha >= 1.0)
        out[graded] = np.clip(mid[graded], 1, 99).astype(np.int8)
    out[occ > occupied_thresh] = OCCUPIED
    out[occ < free_thresh] = FREE
    return np.ascontiguousarray(out[::-1])


def rotate_grid(data: npt.NDArray[np.int8], resolution: float, origin_x: float,
                origin_y: float, yaw: float) -> OccupancyMap:
    """Resample a grid whose lower-left corner is at ``(origin_x, origin_y)`` (m) and whose
    x axis points at ``yaw`` (rad, world frame) onto an axis-aligned grid of the same resolution
    that covers it (nearest neighbour: each new cell takes the source cell under its centre;
    cells outside the source are unknown)."""
    h, w = data.shape
    c, s = math.cos(yaw), math.sin(yaw)
    lx = np.array([0.0, w, 0.0, w]) * resolution
    ly = np.array([0.0, 0.0, h, h]) * resolution
    cx, cy = origin_x + c * lx - s * ly, origin_y + s * lx + c * ly
    # Round the corner box to the cell grid first so 90-degree turns keep their exact size.
    x0, y0 = float(cx.min()), float(cy.min())
    nw = max(1, math.ceil((float(cx.max()) - x0) / resolution - 1e-6))
    nh = max(1, math.ceil((float(cy.max()) - y0) / resolution - 1e-6))
    xs = x0 + (np.arange(nw) + 0.5) * resolution - origin_x
    ys = y0 + (np.arange(nh) + 0.5) * resolution - origin_y
    # source cell coordinates of the new cell centres, (nh, nw), by broadcasting 1-D terms
    si = np.floor((c / resolution) * xs[None, :] + (s / resolution) * ys[:, None])
    sj = np.floor((-s / resolution) * xs[None, :] + (c / resolution) * ys[:, None])
    inside = (si >= 0) & (si < w) & (sj >= 0) & (sj < h)
    picked = data[np.clip(sj, 0, h - 1).astype(np.intp), np.clip(si, 0, w - 1).astype(np.intp)]
    out = np.where(inside, picked, UNKNOWN).astype(np.int8)
    return OccupancyMap(out, resolution, x0, y0)


def load_map_yaml(path: Path | str, *,
                  warn: Callable[[str], None] | None = None) -> OccupancyMap:
    """Read a ROS map_server YAML file and its image into an :class:`OccupancyMap`.

    Changes made on load (a rotated origin resampled, an ignored key) are reported through
    ``warn`` (default: :func:`warnings.warn` with :class:`MapFileWarning`)."""
    path = Path(path)

    def _warn(msg: str) -> None:
        if warn is not None:
            warn(msg)
        else:
            warnings.warn(f"{path}: {msg}", MapFileWarning, stacklevel=3)

    doc, _ = load_yaml_mapping(path)
    for key in _REQUIRED:
        if key not in doc:
            raise ArenaError(path, key, "missing required key (ROS map_server needs it)")
    image = doc["image"]
    if not isinstance(image, str) or not image.strip():
        raise ArenaError(path, "image", f"must be a file name, got {image!r}")
    resolution = _number(path, "resolution", doc["resolution"])
    if resolution <= 0.0:
        raise ArenaError(path, "resolution", f"must be > 0 m/cell, got {resolution}")
    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) != 3:
        raise ArenaError(path, "origin", f"must be [x, y, yaw], got {origin!r}")
    ox, oy, oyaw = (_number(path, f"origin[{i}]", v) for i, v in enumerate(origin))
    negate_raw = doc["negate"]
    if isinstance(negate_raw, bool):
        negate = negate_raw
    elif isinstance(negate_raw, int) and negate_raw in (0, 1):
        negate = bool(negate_raw)
    else:
        raise ArenaError(path, "negate", f"must be 0 or 1, got {negate_raw!r}")
    occ_th = _number(path, "occupied_thresh", doc["occupied_thresh"])
    free_th = _number(path, "free_thresh", doc["free_thresh"])
    if not 0.0 <= occ_th <= 1.0:
        raise ArenaError(path, "occupied_thresh", f"must be in [0, 1], got {occ_th}")
    if not 0.0 <= free_th <= 1.0:
        raise ArenaError(path, "free_thresh", f"must be in [0, 1], got {free_th}")
    if free_th > occ_th:
        raise ArenaError(path, "free_thresh",
                         f"must not exceed occupied_thresh ({free_th} > {occ_th})")
    mode = doc.get("mode", "trinary")
    if mode not in _MODES:
        raise ArenaError(path, "mode", f"must be one of {', '.join(_MODES)}, got {mode!r}")
    if mode == "scale" and occ_th <= free_th:
        raise ArenaError(path, "occupied_thresh", "scale mode needs occupied_thresh > free_thresh")
    rounding = doc.get("scale_rounding", "ros1")
    if rounding not in _SCALE_ROUNDINGS:
        raise ArenaError(path, "scale_rounding",
                         f"must be one of {', '.join(_SCALE_ROUNDINGS)}, got {rounding!r}")
    if mode == "raw" and negate:
        _warn("negate is ignored in raw mode (as Nav2 does)")
    image_path = Path(image).expanduser()
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    pixels = read_map_image(image_path, path)
    data = trinary_from_image(pixels, negate=negate, occupied_thresh=occ_th,
                              free_thresh=free_th, mode=str(mode), scale_rounding=str(rounding))
    if abs(oyaw) <= 1e-9:
        return OccupancyMap(data, resolution, ox, oy)
    rotated = rotate_grid(data, resolution, ox, oy, oyaw)
    quarter = oyaw / (math.pi / 2)
    how = ("lossless (a multiple of 90 degrees)" if abs(quarter - round(quarter)) < 1e-9
           else "nearest neighbour, cells may move by up to half a cell diagonal")
    _warn(f"origin yaw {oyaw:g} rad: the {data.shape[1]} x {data.shape[0]} grid was resampled "
          f"onto an axis-aligned {rotated.width} x {rotated.height} grid with origin "
          f"({rotated.origin_x:.3f}, {rotated.origin_y:.3f}) ({how}); ocu-sim works on "
          "axis-aligned grids")
    return rotated


def _fmt(v: float) -> str:
    """map_saver's ``%f`` when it is exact, else the shortest round-tripping repr."""
    s = f"{v:.6f}"
    return s if float(s) == v else repr(float(v))


def save_map_yaml(occ_map: OccupancyMap, directory: Path | str, name: str = "map") -> Path:
    """Write ``<name>.yaml`` and ``<name>.pgm`` like ROS ``map_saver``; returns the YAML path.

    Cells: 100 -> 0 (black), 0 -> 254 (white), anything else -> 205 (grey, unknown).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    img = occ_map.to_image()
    h, w = img.shape
    header = (f"P5\n# CREATOR: ocu-sim save_map_yaml {occ_map.resolution:.3f} m/pix\n"
              f"{w} {h}\n255\n").encode("ascii")
    pgm = directory / f"{name}.pgm"
    pgm.write_bytes(header + img.tobytes())
    yml = directory / f"{name}.yaml"
    yml.write_text(
        f"image: {name}.pgm\n"
        f"resolution: {_fmt(occ_map.resolution)}\n"
        f"origin: [{_fmt(occ_map.origin_x)}, {_fmt(occ_map.origin_y)}, 0.000000]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n\n",
        encoding="utf-8")
    return yml
