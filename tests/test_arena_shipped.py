"""The shipped arenas (arenas/): they load, pass the checks and match their specifications."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from scipy.spatial import cKDTree

from ocu_server.arena import loader
from ocu_server.arena.loader import Arena, check_arena, list_arenas, load_arena
from ocu_server.arena.scenario import LaserNoiseRegion, SecondaryTaskRegion, WeakCommsRegion

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ("sim_maze", "training", "usar_office")


@pytest.fixture(autouse=True)
def _no_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(loader.ENV_VAR, raising=False)


def gen_module() -> ModuleType:
    """scripts/gen_arenas.py imported as a module (it is not part of the package)."""
    if "gen_arenas" in sys.modules:
        return sys.modules["gen_arenas"]
    spec = importlib.util.spec_from_file_location("gen_arenas", ROOT / "scripts" / "gen_arenas.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["gen_arenas"] = mod
    spec.loader.exec_module(mod)
    return mod


def gap_m(m_occ: np.ndarray, arena_map: Arena, left: tuple[float, float, float, float],
          right: tuple[float, float, float, float]) -> float:
    """Clear distance (m) between the occupied cells in two world windows."""
    occ = arena_map.world

    def cells(win: tuple[float, float, float, float]) -> np.ndarray:
        iy, ix = np.nonzero(m_occ)
        x, y = occ.cell_to_world(ix, iy)
        keep = (x >= win[0]) & (x <= win[2]) & (y >= win[1]) & (y <= win[3])
        return np.column_stack([x[keep], y[keep]])

    a, b = cells(left), cells(right)
    d, _ = cKDTree(a).query(b)
    return float(d.min()) - occ.resolution


def test_all_shipped_arenas_listed_and_pass_check() -> None:
    infos = {a.name: a for a in list_arenas()}
    assert set(SHIPPED) <= set(infos)
    for name in SHIPPED:
        assert infos[name].description
        report = check_arena(name)
        assert report.ok, report.format()
        assert report.arena.static_map.resolution == 0.025
        assert all(leg["length_m"] is not None for leg in report.summary["legs"])


def test_sim_maze_is_faithful() -> None:
    gen = gen_module()
    a = load_arena("sim_maze")
    m = a.static_map
    for x1, y1, x2, y2 in gen.SIM_MAZE_WALLS:
        for t in (0.0, 0.5, 1.0):
            assert m.value_at(x1 + t * (x2 - x1), y1 + t * (y2 - y1)) == 100
    assert len(gen.SIM_MAZE_BOXES) == 10
    for x0, y0, x1, y1 in gen.SIM_MAZE_BOXES:
        assert m.value_at((x0 + x1) / 2, (y0 + y1) / 2) == 100
    xmin, ymin, xmax, ymax = m.bounds
    assert xmin <= -4.49 - 0.45 and xmax >= 6.25 + 0.45
    assert ymin <= -6.27 - 0.45 and ymax >= 7.23 + 0.45
    ys, xs = np.nonzero(m.occupied)
    wx, wy = m.cell_to_world(xs, ys)
    assert wx.min() == pytest.approx(-4.49, abs=0.06) and wx.max() == pytest.approx(6.25, abs=0.06)
    assert wy.min() == pytest.approx(-6.27, abs=0.06) and wy.max() == pytest.approx(7.23, abs=0.06)
    s = a.scenario
    assert a.start.as_tuple() == pytest.approx((-3.90, 6.50, 1.5708), abs=1e-4)
    assert s.route == ["A", "B", "A"]
    pa, pb = a.waypoint("A"), a.waypoint("B")
    assert -4.46 < pa.x < -3.37 and 6.15 < pa.y < 7.19       # top-left alcove
    assert -4.46 < pb.x < -3.33 and -6.26 < pb.y < -5.5      # bottom-left alcove
    assert not a.scenario.obstacles and np.array_equal(a.world.data[m.free], m.data[m.free])
    kinds = sorted(r.kind for r in s.regions)
    assert kinds == ["laser_noise", "secondary_task"]
    noise = next(r for r in s.regions if r.kind == "laser_noise")
    assert noise.kind == "laser_noise" and noise.sigma_factor == 0.2
    assert noise.max_duration_s == 30
    task = next(r for r in s.regions if isinstance(r, SecondaryTaskRegion))
    assert task.task == "mental_rotation"
    (nx, ny), (tx, ty) = noise.centroid, task.centroid
    assert math.hypot(nx - tx, ny - ty) > 3.0            # apart from each other
    legs = check_arena("sim_maze").summary["legs"]
    for leg in legs[1:]:                                  # A -> B and B -> A
        assert leg["crossings"] == {noise.name: 1, task.name: 1}


def test_usar_office() -> None:
    a = load_arena("usar_office")
    s = a.scenario
    report = check_arena(a.root)
    assert report.summary["free_area_m2"] == pytest.approx(101.0, abs=3.0)
    assert s.route == ["A", "B", "C", "D", "A"]
    # doors 0.9-1.0 m clear in the static map; the unmapped box narrows office 1's to ~0.7 m
    gen = gen_module()
    for lo, hi in (gen.USAR_DOOR1, gen.USAR_DOOR2):
        c = (lo + hi) / 2
        left, right = (c - 1.0, 1.6, c - 0.2, 2.0), (c + 0.2, 1.6, c + 1.0, 2.0)
        assert 0.9 <= gap_m(a.static_map.occupied, a, left, right) <= 1.0
    lo, hi = gen.USAR_DOOR1
    narrowed = gap_m(a.world.occupied, a, (lo - 1.0, 1.6, lo, 2.0), (lo + 0.2, 1.6, hi + 1, 2.6))
    assert narrowed == pytest.approx(0.70, abs=0.05)
    assert len(s.obstacles) == 1
    box = s.obstacles[0]
    bx, by = box.centroid
    assert a.static_map.value_at(bx, by) == 0 and a.world.value_at(bx, by) == 100
    comms = [r for r in s.regions if isinstance(r, WeakCommsRegion)]
    assert len(comms) == 1 and comms[0].contains(a.waypoint("C").x, a.waypoint("C").y)
    assert (comms[0].latency_ms, comms[0].jitter_ms, comms[0].drop_rate) == (400, 100, 0.05)
    assert sum(r.kind == "laser_noise" for r in s.regions) == 1
    tasks = [r for r in s.regions if isinstance(r, SecondaryTaskRegion)]
    assert sorted(t.on_leg_from or "" for t in tasks) == ["B", "C", "D"]
    assert all(t.task == "floor_plan" for t in tasks)
    legs = report.summary["legs"]
    for t in tasks:
        leg = next(lg for lg in legs if lg["from"] == t.on_leg_from)
        assert leg["crossings"].get(t.name) == 1     # met on leaving the area
    for area in ("B", "C", "D"):
        assert sum(v.area == area for v in s.victims) == 1
        assert sum(h.area == area for h in s.hazards) == 1
    assert {v.status for v in s.victims} == {"alive", "dead"}
    assert {h.kind for h in s.hazards} == {"radiation", "flammable", "biohazard"}


def test_training() -> None:
    a = load_arena("training")
    assert a.scenario.training and a.scenario.route == ["A", "B"]
    ys, xs = np.nonzero(a.static_map.occupied)
    wx, wy = a.static_map.cell_to_world(xs, ys)
    assert wx.max() - wx.min() == pytest.approx(3.25 + 0.08, abs=0.05)
    assert wy.max() - wy.min() == pytest.approx(7.58 + 0.08, abs=0.05)
    assert len(gen_module().TRAINING_BOXES) == 4


def test_generator_reproduces_shipped_files(tmp_path: Path) -> None:
    gen = gen_module()
    assert gen.main(["--out", str(tmp_path)]) == 0
    for name in SHIPPED:
        for f in ("map.yaml", "map.pgm", "scenario.yaml"):
            assert (tmp_path / name / f).read_bytes() == (ROOT / "arenas" / name / f).read_bytes()


def test_sim_maze_noise_and_task_fire_on_both_legs() -> None:
    """The 2017 experiment: the noise (<= 30 s per leg) and the task hit on each leg."""
    s = load_arena("sim_maze").scenario
    noise = next(r for r in s.regions if isinstance(r, LaserNoiseRegion))
    task = next(r for r in s.regions if isinstance(r, SecondaryTaskRegion))
    assert noise.trigger == "each_leg" and noise.max_duration_s == 30
    assert task.trigger == "each_leg"
    report = check_arena("sim_maze")
    for leg in report.summary["legs"][1:]:
        assert leg["fires"] == {noise.name: 1, task.name: 1}
    assert "trigger each_leg, for <= 30 s" in report.format()
