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
* ``mode: raw`` and a non-zero origin yaw are rejected with an :class:`ArenaError`.

Writing (:func:`save_map_yaml`) follows ``map_saver``: P5 PGM with occupied 0, free 254,
unknown 205 and thresholds 0.65 / 0.196, so a save/load round trip is exact.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ocu_server.arena.errors import ArenaError
from ocu_server.arena.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
from ocu_server.arena.yamlio import load_yaml_mapping

__all__ = ["load_map_yaml", "read_map_image", "save_map_yaml", "trinary_from_image"]

_REQUIRED = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_MODES = ("trinary", "scale", "raw")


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
                       free_thresh: float, mode: str = "trinary") -> npt.NDArray[np.int8]:
    """map_server's pixel -> cell rule on an ``(H, W, C)`` image (row 0 = top).

    Returns the grid in OccupancyGrid order (row 0 = bottom).
    """
    n_channels = pixels.shape[2]
    has_alpha = n_channels in (2, 4)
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


def load_map_yaml(path: Path | str) -> OccupancyMap:
    """Read a ROS map_server YAML file and its image into an :class:`OccupancyMap`."""
    path = Path(path)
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
    if abs(oyaw) > 1e-9:
        raise ArenaError(path, "origin[2]",
                         f"a rotated map (yaw {oyaw} rad) is not supported; use yaw 0")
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
    if mode == "raw":
        raise ArenaError(path, "mode", "mode 'raw' is not supported; use trinary or scale")
    if mode == "scale" and occ_th <= free_th:
        raise ArenaError(path, "occupied_thresh", "scale mode needs occupied_thresh > free_thresh")
    image_path = Path(image).expanduser()
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    pixels = read_map_image(image_path, path)
    data = trinary_from_image(pixels, negate=negate, occupied_thresh=occ_th,
                              free_thresh=free_th, mode=str(mode))
    return OccupancyMap(data, resolution, ox, oy)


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
