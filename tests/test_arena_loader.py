"""Arena loading, world construction and error reporting (ocu_server.arena.loader)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

from ocu_server.arena import loader
from ocu_server.arena.errors import ArenaError
from ocu_server.arena.loader import check_arena, list_arenas, load_arena
from ocu_server.arena.mapfile import load_map_yaml, save_map_yaml
from ocu_server.arena.occupancy import OccupancyMap

REAL_MAP = Path("/work/shared/reference_maps/uob_cs_2017/map.yaml")
RES = 0.05


def room_map(w: float = 4.0, h: float = 3.0, divider: bool = False) -> OccupancyMap:
    """A w x h m room (origin 0, 0) with a one-cell wall all round; optional full wall x=2."""
    data = np.zeros((round(h / RES), round(w / RES)), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    if divider:
        data[:, round(2.0 / RES)] = 100
    return OccupancyMap(data, RES, 0.0, 0.0)


SCENARIO = """\
name: tiny
description: a test room
map: map.yaml
start: {x: 0.5, y: 0.5, theta: 0.0}
waypoints:
  A: {x: 3.5, y: 2.5, theta: 1.0}
  B: {x: 0.5, y: 2.5}
route: [A, B]
regions:
  - {name: noise, kind: laser_noise, rect: [1.0, 1.0, 2.0, 2.0], sigma_factor: 0.2}
  - {name: task, kind: secondary_task, polygon: [[2.5, 0.2], [3.5, 0.2], [3.0, 1.0]],
     task: mental_rotation}
obstacles:
  - {name: box, rect: [1.5, 2.2, 2.0, 2.8]}
"""


def make_arena(d: Path, scenario: str = SCENARIO, occ: OccupancyMap | None = None) -> Path:
    d.mkdir(parents=True, exist_ok=True)
    save_map_yaml(occ if occ is not None else room_map(), d, "map")
    (d / "scenario.yaml").write_text(scenario)
    return d


def error_of(path: Path | str) -> ArenaError:
    with pytest.raises(ArenaError) as ei:
        load_arena(path)
    text = str(ei.value)
    assert "\n" not in text
    assert text == f"{ei.value.file}: {ei.value.field}: {ei.value.reason}"
    return ei.value


def test_load_by_folder_and_file(tmp_path: Path) -> None:
    d = make_arena(tmp_path / "tiny")
    a = load_arena(d)
    b = load_arena(d / "scenario.yaml")
    assert a.name == b.name == "tiny"
    assert a.root == d and a.scenario_path == d / "scenario.yaml"
    assert a.waypoint("A").as_tuple() == (3.5, 2.5, 1.0)
    assert [p.x for p in a.route_poses()] == [0.5, 3.5, 0.5]
    assert a.scenario.regions[1].contains(3.0, 0.5)


def test_obstacles_in_world_not_in_static_map(tmp_path: Path) -> None:
    a = load_arena(make_arena(tmp_path / "tiny"))
    assert a.static_map.value_at(1.75, 2.5) == 0
    assert a.world.value_at(1.75, 2.5) == 100
    # the box covers exactly the cells it overlaps: 0.5 x 0.6 m = 10 x 12 cells
    added = a.world.occupied & ~a.static_map.occupied
    assert int(added.sum()) == 10 * 12
    assert a.world.value_at(1.45, 2.5) == 0 and a.world.value_at(2.05, 2.5) == 0


def test_unknown_is_solid(tmp_path: Path) -> None:
    m = room_map()
    m.data[20:25, 60:70] = -1
    a = load_arena(make_arena(tmp_path / "u", occ=m))
    assert a.static_map.unknown.sum() == 50 and not a.world.unknown.any()
    b = load_arena(make_arena(tmp_path / "v", SCENARIO + "unknown_is_solid: false\n", occ=m))
    assert b.world.unknown.sum() == 50


def test_malformed_yaml_names_line(tmp_path: Path) -> None:
    d = make_arena(tmp_path / "t", SCENARIO.replace("route: [A, B]", "route: [A, B"))
    e = error_of(d)
    assert e.file == str(d / "scenario.yaml") and e.field.startswith("line ")
    assert "malformed YAML" in e.reason


def test_duplicate_yaml_key(tmp_path: Path) -> None:
    d = make_arena(tmp_path / "t", SCENARIO + "route: [B]\n")
    e = error_of(d)
    assert "duplicate key 'route'" in e.reason and e.field.startswith("line 15")


def test_missing_key(tmp_path: Path) -> None:
    text = "\n".join(ln for ln in SCENARIO.splitlines() if not ln.startswith("start:"))
    e = error_of(make_arena(tmp_path / "t", text))
    assert (e.field, e.reason) == ("start", "missing required field")


def test_bad_rect_field_path_and_line(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO.replace("[1.0, 1.0, 2.0, 2.0]",
                                                             "[2.0, 1.0, 1.0, 2.0]")))
    assert e.field == "regions[0].rect"
    assert "xmin < xmax" in e.reason and "(line 10)" in e.reason


def test_unknown_field_and_kind(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO + "speed: 3\n"))
    assert (e.field, e.reason) == ("speed", "unknown field (not allowed here) (line 15)")
    e = error_of(make_arena(tmp_path / "u", SCENARIO.replace("kind: laser_noise", "kind: x")))
    assert e.field == "regions[0]"


def test_start_in_wall(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO.replace("{x: 0.5, y: 0.5, theta: 0.0}",
                                                             "{x: 0.02, y: 0.5}")))
    assert e.field == "start" and "occupied" in e.reason


def test_start_footprint_overlaps_wall_or_obstacle(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO.replace("{x: 0.5, y: 0.5, theta: 0.0}",
                                                             "{x: 0.2, y: 0.5}")))
    assert e.field == "start" and "footprint" in e.reason
    # 0.2 m from the unmapped box: free in the static map, but the robot does not fit
    e = error_of(make_arena(tmp_path / "u", SCENARIO.replace("B: {x: 0.5, y: 2.5}",
                                                             "B: {x: 1.3, y: 2.5}")))
    assert e.field == "waypoints.B" and "footprint" in e.reason


def test_waypoint_outside_map(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO.replace("{x: 3.5, y: 2.5, theta: 1.0}",
                                                             "{x: 5.0, y: 2.5}")))
    assert e.field == "waypoints.A" and "outside the map" in e.reason


def test_waypoint_in_unknown(tmp_path: Path) -> None:
    m = room_map()
    m.data[45:55, 65:75] = -1   # around (3.5, 2.5)
    e = error_of(make_arena(tmp_path / "t", occ=m))
    assert e.field == "waypoints.A" and "unknown" in e.reason


def test_unknown_route_name(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", SCENARIO.replace("route: [A, B]", "route: [A, C]")))
    assert e.field == "route[1]" and "unknown waypoint 'C'" in e.reason and "A, B" in e.reason


def test_unreachable_waypoint(tmp_path: Path) -> None:
    e = error_of(make_arena(tmp_path / "t", occ=room_map(divider=True)))
    assert e.field == "route[0]" and "unreachable waypoint 'A'" in e.reason


def test_world_blocked_by_obstacle(tmp_path: Path) -> None:
    text = SCENARIO.replace("[1.5, 2.2, 2.0, 2.8]", "[1.9, 0.0, 2.1, 3.0]")
    e = error_of(make_arena(tmp_path / "t", text))
    assert e.field == "route[0]" and "unmapped obstacles" in e.reason


def test_missing_files(tmp_path: Path) -> None:
    e = error_of(tmp_path / "nowhere")
    assert e.field == "file" and "not found" in e.reason
    d = make_arena(tmp_path / "t", SCENARIO.replace("map: map.yaml", "map: other.yaml"))
    e = error_of(d)
    assert e.field == "map" and "other.yaml" in e.reason


def test_unknown_arena_name_lists_known() -> None:
    e = error_of("no_such_arena")
    assert e.field == "arena" and "sim_maze" in e.reason and "training" in e.reason


def test_env_var_search_path(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    make_arena(tmp_path / "extra" / "tiny")
    make_arena(tmp_path / "extra" / "sim_maze", SCENARIO.replace("name: tiny", "name: shadow"))
    monkeypatch.setenv(loader.ENV_VAR, str(tmp_path / "extra"))
    assert load_arena("tiny").name == "tiny"
    assert load_arena("sim_maze").name == "shadow"     # the env folder comes first
    names = {a.name: a for a in list_arenas()}
    assert {"tiny", "sim_maze", "usar_office", "training"} <= set(names)
    assert names["tiny"].description == "a test room"
    assert names["sim_maze"].path == tmp_path / "extra" / "sim_maze"


def test_check_report(tmp_path: Path) -> None:
    r = check_arena(make_arena(tmp_path / "tiny"))
    assert r.ok
    s = r.summary
    assert s["map_cells"] == (80, 60) and s["resolution"] == RES
    assert s["free_area_m2"] == pytest.approx(78 * 58 * RES * RES)
    assert s["world_free_area_m2"] == pytest.approx(s["free_area_m2"] - 0.3)
    assert [leg["to"] for leg in s["legs"]] == ["A", "B"]
    assert s["legs"][0]["length_m"] == pytest.approx(np.hypot(3.0, 2.0), rel=0.15)
    text = r.format()
    assert "free area" in text and "waypoint A" in text and text.endswith("OK")
    assert any("inflation radius" in w for w in r.warnings)


def test_check_collects_errors_without_raising(tmp_path: Path) -> None:
    d = make_arena(tmp_path / "t", SCENARIO.replace("route: [A, B]", "route: [A, C, D]"))
    with pytest.raises(ArenaError):
        check_arena(d)
    r = check_arena(d, raise_on_error=False)
    assert [e.field for e in r.errors] == ["route[1]", "route[2]"]
    assert "FAILED (2 error(s))" in r.format()


@pytest.mark.skipif(not REAL_MAP.is_file(), reason="reference ROS maps not available")
def test_scenario_on_real_ros_map(tmp_path: Path) -> None:
    m = load_map_yaml(REAL_MAP)
    clearance = loader._clearance_field(loader._solid(m, True), m.resolution)
    iy, ix = np.unravel_index(int(np.argmax(clearance)), clearance.shape)
    x, y = (float(v) for v in m.cell_to_world(ix, iy))
    (tmp_path / "scenario.yaml").write_text(textwrap.dedent(f"""\
        name: uob
        map: {REAL_MAP}
        start: {{x: {x}, y: {y}}}
        waypoints: {{A: {{x: {x + 0.1}, y: {y}}}}}
        route: [A]
        """))
    r = check_arena(tmp_path)
    assert r.ok and r.summary["map_cells"] == (2208, 1632)
    assert 50 < r.summary["free_area_m2"] < 2208 * 1632 * 0.025**2


def test_rotated_map_origin_loads_and_checks(tmp_path: Path) -> None:
    """A Nav2 map with origin yaw != 0 is resampled on load; ``arena check`` says so."""
    d = make_arena(tmp_path / "rot", textwrap.dedent("""\
        name: rot
        map: map.yaml
        start: {x: 0.5, y: 0.5, theta: 0.0}
        waypoints:
          A: {x: 2.5, y: 3.5}
        route: [A]
        """))
    yml = d / "map.yaml"
    # the 4 x 3 m room turned a quarter: its x axis along world +y, so it spans x 0..3, y 0..4
    yml.write_text(yml.read_text().replace("origin: [0.000000, 0.000000, 0.000000]",
                                           "origin: [3.0, 0.0, 1.5707963267948966]"))
    report = check_arena(d)
    assert report.ok
    occ = report.arena.static_map
    assert (occ.width, occ.height) == (60, 80)
    assert occ.origin_x == pytest.approx(0.0) and occ.origin_y == pytest.approx(0.0)
    assert any("resampled" in w and "map.yaml" in w for w in report.warnings)
    assert "resampled" in report.format()
    assert report.summary["legs"][0]["length_m"] is not None
