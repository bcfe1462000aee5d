"""ROS map_server semantics of ocu_server.arena.mapfile."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from ocu_server.arena.errors import ArenaError
from ocu_server.arena.mapfile import MapFileWarning, load_map_yaml, rotate_grid, save_map_yaml
from ocu_server.arena.occupancy import OccupancyMap

REAL_MAP = Path("/work/shared/reference_maps/uob_cs_2017/map.yaml")


def write_yaml(d: Path, image: str = "map.pgm", *, negate: int = 0, occ: float = 0.65,
               free: float = 0.196, origin: str = "[-1.0, 2.0, 0.0]", res: float = 0.05,
               extra: str = "") -> Path:
    p = d / "map.yaml"
    p.write_text(f"image: {image}\nresolution: {res}\norigin: {origin}\nnegate: {negate}\n"
                 f"occupied_thresh: {occ}\nfree_thresh: {free}\n{extra}")
    return p


def write_pgm(path: Path, img: np.ndarray, plain: bool = False) -> None:
    h, w = img.shape
    if plain:
        body = "\n".join(" ".join(str(int(v)) for v in row) for row in img)
        path.write_text(f"P2\n# test\n{w} {h}\n255\n{body}\n")
    else:
        path.write_bytes(f"P5\n{w} {h}\n255\n".encode() + img.astype(np.uint8).tobytes())


def load_row(tmp_path: Path, values: list[int], **kw: object) -> np.ndarray:
    write_pgm(tmp_path / "map.pgm", np.array([values], dtype=np.uint8))
    return np.asarray(load_map_yaml(write_yaml(tmp_path, **kw)).data[0])  # type: ignore[arg-type]


def test_trinary_thresholds_exact(tmp_path: Path) -> None:
    # p = (255 - v) / 255: v = 89 -> 0.6510 > 0.65 occupied; 90 -> 0.6471 unknown;
    # 205 -> 0.19608 (not < 0.196) unknown; 206 -> 0.1922 free; 0 occupied; 254/255 free.
    row = load_row(tmp_path, [0, 89, 90, 128, 205, 206, 254, 255])
    assert row.tolist() == [100, 100, -1, -1, -1, 0, 0, 0]


def test_negate_inverts(tmp_path: Path) -> None:
    # p = v / 255: 166 -> 0.651 occupied; 165 -> 0.647 unknown; 50 -> 0.196 unknown; 49 free
    row = load_row(tmp_path, [255, 166, 165, 50, 49, 0], negate=1)
    assert row.tolist() == [100, 100, -1, -1, 0, 0]


def test_custom_thresholds(tmp_path: Path) -> None:
    row = load_row(tmp_path, [0, 100, 200, 255], occ=0.9, free=0.5)
    # p: 1.0, 0.608, 0.216, 0.0
    assert row.tolist() == [100, -1, 0, 0]


def test_flip_and_origin(tmp_path: Path) -> None:
    img = np.full((3, 4), 254, dtype=np.uint8)
    img[0, 0] = 0      # top-left pixel
    img[2, 3] = 205    # bottom-right pixel
    write_pgm(tmp_path / "map.pgm", img)
    m = load_map_yaml(write_yaml(tmp_path, origin="[-1.0, 2.0, 0.0]", res=0.5))
    assert (m.width, m.height, m.resolution) == (4, 3, 0.5)
    assert m.data[2, 0] == 100          # top of the image -> highest row
    assert m.data[0, 3] == -1
    assert (m.origin_x, m.origin_y) == (-1.0, 2.0)
    assert m.value_at(-1.0 + 0.25, 2.0 + 1.25) == 100   # top-left cell in world coordinates
    assert m.value_at(-1.0 + 1.75, 2.0 + 0.25) == -1
    assert m.bounds == (-1.0, 2.0, 1.0, 3.5)


def test_plain_pgm_p2(tmp_path: Path) -> None:
    img = np.array([[0, 254], [205, 255]], dtype=np.uint8)
    write_pgm(tmp_path / "map.pgm", img, plain=True)
    m = load_map_yaml(write_yaml(tmp_path))
    assert m.data.tolist() == [[-1, 0], [100, 0]]


def test_png_grey_and_rgb_averaging(tmp_path: Path) -> None:
    grey = np.array([[0, 254, 205]], dtype=np.uint8)
    Image.fromarray(grey, mode="L").save(tmp_path / "g.png")
    assert load_map_yaml(write_yaml(tmp_path, "g.png")).data.tolist() == [[100, 0, -1]]
    # RGB: mean (255,0,0) = 85 -> p 0.667 occupied; (255,255,0) = 170 -> 0.333 unknown;
    # (250,255,255) -> 253.3 -> free; (0,0,255) = 85 -> occupied
    rgb = np.array([[[255, 0, 0], [255, 255, 0], [250, 255, 255], [0, 0, 255]]], dtype=np.uint8)
    Image.fromarray(rgb, mode="RGB").save(tmp_path / "c.png")
    assert load_map_yaml(write_yaml(tmp_path, "c.png")).data.tolist() == [[100, -1, 0, 100]]


def test_rgba_trinary_averages_alpha(tmp_path: Path) -> None:
    # map_server quirk: in trinary mode alpha is averaged in with the colour channels.
    rgba = np.array([[[0, 0, 0, 255], [255, 255, 255, 0], [255, 255, 255, 255]]], dtype=np.uint8)
    Image.fromarray(rgba, mode="RGBA").save(tmp_path / "a.png")
    # means: 63.75 -> p 0.75 occupied; 191.25 -> p 0.25 unknown; 255 -> free
    assert load_map_yaml(write_yaml(tmp_path, "a.png")).data.tolist() == [[100, -1, 0]]


def test_scale_mode(tmp_path: Path) -> None:
    row = load_row(tmp_path, [0, 128, 255], extra="mode: scale\n")
    p = (255 - 128) / 255
    expected_mid = int(1 + 98 * (p - 0.196) / (0.65 - 0.196))
    assert row.tolist() == [100, expected_mid, 0]


@pytest.mark.parametrize(("extra", "origin", "field"), [
    ("mode: fancy\n", "[0, 0, 0]", "mode"),
    ("mode: scale\nscale_rounding: ros2\n", "[0, 0, 0]", "scale_rounding"),
    ("", "[0, 0]", "origin"),
])
def test_rejected_options(tmp_path: Path, extra: str, origin: str, field: str) -> None:
    write_pgm(tmp_path / "map.pgm", np.zeros((2, 2), dtype=np.uint8))
    with pytest.raises(ArenaError) as ei:
        load_map_yaml(write_yaml(tmp_path, origin=origin, extra=extra))
    assert ei.value.field == field
    assert str(ei.value).startswith(str(tmp_path / "map.yaml") + f": {field}: ")


def test_missing_key_and_bad_image(tmp_path: Path) -> None:
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
                 "occupied_thresh: 0.65\n")
    with pytest.raises(ArenaError, match="free_thresh: missing required key"):
        load_map_yaml(p)
    with pytest.raises(ArenaError, match="image: image file not found"):
        load_map_yaml(write_yaml(tmp_path))
    (tmp_path / "map.pgm").write_bytes(b"this is not an image")
    with pytest.raises(ArenaError, match="image: cannot read image"):
        load_map_yaml(write_yaml(tmp_path))
    with pytest.raises(ArenaError, match="resolution: must be > 0"):
        load_map_yaml(write_yaml(tmp_path, res=-1.0))
    with pytest.raises(ArenaError, match="file: file not found"):
        load_map_yaml(tmp_path / "nope.yaml")


def test_malformed_yaml_gives_line(tmp_path: Path) -> None:
    p = tmp_path / "map.yaml"
    p.write_text("image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0\nnegate: 0\n")
    with pytest.raises(ArenaError) as ei:
        load_map_yaml(p)
    assert ei.value.field.startswith("line ")
    assert "\n" not in str(ei.value)


def test_absolute_image_path(tmp_path: Path) -> None:
    (tmp_path / "img").mkdir()
    write_pgm(tmp_path / "img" / "x.pgm", np.zeros((2, 3), dtype=np.uint8))
    m = load_map_yaml(write_yaml(tmp_path, str(tmp_path / "img" / "x.pgm")))
    assert m.occupied.all() and m.data.shape == (2, 3)


def test_round_trip_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int8), size=(37, 53))
    m = OccupancyMap(data, 0.025, -12.3456789, 4.2)
    yml = save_map_yaml(m, tmp_path / "out", "floor")
    assert (tmp_path / "out" / "floor.pgm").read_bytes().startswith(b"P5\n")
    assert "free_thresh: 0.196" in yml.read_text()
    back = load_map_yaml(yml)
    np.testing.assert_array_equal(back.data, m.data)
    assert (back.resolution, back.origin_x, back.origin_y) == (0.025, -12.3456789, 4.2)
    # and the written image is the map_saver palette
    img = np.asarray(Image.open(tmp_path / "out" / "floor.pgm"))
    assert set(np.unique(img).tolist()) <= {0, 205, 254}


@pytest.mark.skipif(not REAL_MAP.is_file(), reason="reference ROS maps not available")
def test_real_ros_map() -> None:
    m = load_map_yaml(REAL_MAP)
    assert (m.width, m.height) == (2208, 1632)
    assert m.resolution == pytest.approx(0.025)
    assert m.origin_x == pytest.approx(-17.4) and m.origin_y == pytest.approx(-34.2)
    free, occ, unk = m.free.mean(), m.occupied.mean(), m.unknown.mean()
    assert free + occ + unk == pytest.approx(1.0)
    assert 0.01 < free < 0.3        # a building floor inside lots of unknown space
    assert 0.001 < occ < free       # thin walls
    assert unk > 0.5


# -- Nav2 compatibility: raw mode, Nav2 scale rounding, rotated origins ----------------------
def test_raw_mode_like_nav2(tmp_path: Path) -> None:
    # Nav2: the rounded grey value is the cell when it is 0..100, else unknown.
    row = load_row(tmp_path, [0, 1, 50, 100, 101, 205, 255], extra="mode: raw\n")
    assert row.tolist() == [0, 1, 50, 100, -1, -1, -1]


def test_raw_mode_rgb_mean_and_negate_ignored(tmp_path: Path) -> None:
    img = np.array([[[30, 60, 90], [99, 100, 102], [200, 0, 0]]], dtype=np.uint8)
    Image.fromarray(img, "RGB").save(tmp_path / "map.png")
    seen: list[str] = []
    m = load_map_yaml(write_yaml(tmp_path, "map.png", negate=1, extra="mode: raw\n"),
                      warn=seen.append)
    assert m.data[0].tolist() == [60, 100, 67]  # round(mean of R, G, B); negate not applied
    assert len(seen) == 1 and "negate is ignored" in seen[0]


def test_scale_rounding_nav2(tmp_path: Path) -> None:
    # grey + alpha PNG: opaque pixels graded with rint(100 * ratio); any transparency = unknown
    grey = np.array([[0, 128, 150, 255, 128, 10]], dtype=np.uint8)
    alpha = np.array([[255, 255, 255, 255, 254, 0]], dtype=np.uint8)
    Image.fromarray(np.dstack([grey, alpha]), "LA").save(tmp_path / "map.png")
    m = load_map_yaml(write_yaml(tmp_path, "map.png",
                                 extra="mode: scale\nscale_rounding: nav2\n"))

    def grade(v: int) -> int:
        p = 1.0 - v / 255.0
        return int(np.rint((p - 0.196) / (0.65 - 0.196) * 100.0))

    assert m.data[0].tolist() == [100, grade(128), grade(150), 0, -1, -1]
    # the ROS 1 rule on the same opaque pixels differs (1 + 98 ratio, truncated)
    ros1 = load_map_yaml(write_yaml(tmp_path, "map.png", extra="mode: scale\n"))
    p128 = 1.0 - 128 / 255.0
    assert ros1.data[0, 1] == int(1 + 98 * (p128 - 0.196) / (0.65 - 0.196)) != m.data[0, 1]
    # ROS 1 with alpha: only a fully transparent mid-grey is unknown; thresholds come first, so
    # a transparent dark pixel is still occupied (Nav2: anything not opaque is unknown)
    assert ros1.data[0, 4] == ros1.data[0, 1] and ros1.data[0, 5] == 100


def test_rgb_scale_nav2_is_opaque(tmp_path: Path) -> None:
    # ROS 1 reads an RGB image's blue as alpha; Nav2 treats an image without alpha as opaque.
    img = np.array([[[128, 128, 0]]], dtype=np.uint8)
    Image.fromarray(img, "RGB").save(tmp_path / "map.png")
    nav2 = load_map_yaml(write_yaml(tmp_path, "map.png",
                                    extra="mode: scale\nscale_rounding: nav2\n"))
    assert nav2.data[0, 0] == 100  # mean 85.3 -> p 0.665 > 0.65
    ros1 = load_map_yaml(write_yaml(tmp_path, "map.png", extra="mode: scale\n"))
    assert ros1.data[0, 0] == 100  # occupied by threshold in both


def _write_grid(tmp_path: Path, grid: np.ndarray, origin: str, res: float = 0.5) -> Path:
    """A map file whose cells are ``grid`` (OccupancyGrid order, values 0/100/-1)."""
    img = np.where(grid == 100, 0, np.where(grid == 0, 254, 205)).astype(np.uint8)[::-1]
    write_pgm(tmp_path / "map.pgm", img)
    return write_yaml(tmp_path, origin=origin, res=res)


def test_rotated_origin_quarter_turn_is_exact(tmp_path: Path) -> None:
    grid = np.array([[100, 0, -1], [0, 0, 100]], dtype=np.int8)  # 3 wide, 2 high
    seen: list[str] = []
    m = load_map_yaml(_write_grid(tmp_path, grid, f"[1.0, 2.0, {np.pi / 2!r}]"),
                      warn=seen.append)
    # the grid's x axis points along world +y: a quarter turn counter-clockwise in the world,
    # which is clockwise in array index order (row 0 = lowest y)
    assert m.data.tolist() == np.rot90(grid, -1).tolist()
    assert (m.width, m.height) == (2, 3)
    assert m.origin_x == pytest.approx(0.0) and m.origin_y == pytest.approx(2.0)
    assert len(seen) == 1 and "lossless" in seen[0] and "resampled" in seen[0]
    # the source cell (col 2, row 1) = 100 has its centre at origin + R(90) (2.5, 1.5) * 0.5
    assert m.value_at(1.0 - 0.75, 2.0 + 1.25) == 100


def test_rotated_origin_yaw_one_nearest_neighbour(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    grid = rng.choice(np.array([0, 100, -1], dtype=np.int8), size=(7, 11))
    yaw, ox, oy, res = 1.0, -2.0, 0.5, 0.5  # Nav2's test maps use yaw 1.0
    with pytest.warns(MapFileWarning, match="nearest neighbour"):
        m = load_map_yaml(_write_grid(tmp_path, grid, f"[{ox}, {oy}, {yaw}]", res))
    c, s = np.cos(yaw), np.sin(yaw)
    n_inside = 0
    for iy in range(m.height):
        for ix in range(m.width):
            x = m.origin_x + (ix + 0.5) * res - ox
            y = m.origin_y + (iy + 0.5) * res - oy
            u, v = (c * x + s * y) / res, (-s * x + c * y) / res  # source cell coordinates
            i, j = int(np.floor(u)), int(np.floor(v))
            want = grid[j, i] if 0 <= i < 11 and 0 <= j < 7 else -1
            n_inside += 0 <= i < 11 and 0 <= j < 7
            assert m.data[iy, ix] == want
    assert n_inside > 0.9 * grid.size  # same resolution: about one new cell per source cell
    # the rotated grid's corners are all inside the new axis-aligned bounds
    xmin, ymin, xmax, ymax = m.bounds
    for lx, ly in [(0, 0), (11, 0), (0, 7), (11, 7)]:
        wx, wy = ox + res * (c * lx - s * ly), oy + res * (s * lx + c * ly)
        assert xmin - 1e-9 <= wx <= xmax + 1e-9 and ymin - 1e-9 <= wy <= ymax + 1e-9


def test_rotate_grid_full_turn_is_identity() -> None:
    grid = np.arange(12, dtype=np.int8).reshape(3, 4)
    m = rotate_grid(grid, 0.1, 1.0, -1.0, 2 * np.pi)
    assert m.data.tolist() == grid.tolist()
    assert m.origin_x == pytest.approx(1.0) and m.origin_y == pytest.approx(-1.0)
