"""Floor-plan annotation: Hungarian matching, thresholds, path error, random placements."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ocu_server.arena import load_arena
from ocu_server.arena.scenario import Hazard, Victim
from ocu_server.tasks.floor_plan import (
    FloorPlanAnswer,
    match_marks,
    path_error,
    placements_of,
    randomise_placements,
    resample_path,
    score_floor_plan,
)
from ocu_server.tasks.prompts import DefaultTaskContent, TaskManager


def test_matching_prefers_min_total_distance() -> None:
    # Greedy nearest-first would pair B with m1 (0.1 m) and leave A 1.8 m from m2 (beyond the
    # threshold); the assignment pairs A-m1 (0.9) and B-m2 (0.8): two matches.
    truth = [[0.0, 0.0], [1.0, 0.0]]
    marks = [[0.9, 0.0], [1.8, 0.0]]
    r = match_marks(truth, ["alive", "dead"], marks, ["alive", "alive"], threshold_m=1.0)
    assert r.matched == 2 and r.missing == 0 and r.extra == 0
    assert r.mean_error_m == pytest.approx((0.9 + 0.8) / 2)
    assert r.label_errors == 1


def test_threshold_makes_missing_and_extra() -> None:
    r = match_marks([[0.0, 0.0]], ["alive"], [[1.5, 0.0]], ["alive"], threshold_m=1.0)
    assert (r.matched, r.missing, r.extra, r.mean_error_m) == (0, 1, 1, None)
    r = match_marks([[0.0, 0.0], [5.0, 0.0]], ["a", "b"], [[0.0, 0.8]], ["a"], threshold_m=1.0)
    assert (r.matched, r.missing, r.extra) == (1, 1, 0)
    assert r.mean_error_m == pytest.approx(0.8)
    assert match_marks([], [], [[0, 0]], ["a"]).extra == 1


def test_path_error_closed_forms() -> None:
    driven = [[0.0, 0.0], [10.0, 0.0]]
    assert path_error([[0.0, 0.5], [10.0, 0.5]], driven) == pytest.approx(0.5, abs=1e-9)
    assert path_error(driven, driven) == pytest.approx(0.0, abs=1e-12)
    # Drawn covers only the first half: drawn->driven 0, driven->drawn mean of 0..5 over
    # the second half = 2.5 on half the points -> ~1.25; symmetric mean ~0.625.
    assert path_error([[0.0, 0.0], [5.0, 0.0]], driven) == pytest.approx(0.625, abs=0.01)
    pts = resample_path(driven, 0.5)
    assert len(pts) == 21 and np.allclose(np.diff(pts[:, 0]), 0.5)
    assert path_error([], driven) is None


def test_score_floor_plan() -> None:
    victims = [{"x": 1.0, "y": 1.0, "status": "alive"}, {"x": 4.0, "y": 1.0, "status": "dead"}]
    hazards = [{"x": 2.0, "y": 3.0, "kind": "radiation"}]
    ans = FloorPlanAnswer.model_validate({
        "victims": [{"x": 1.3, "y": 1.4, "status": "alive"},
                    {"x": 4.0, "y": 1.2, "status": "alive"}],
        "hazards": [{"x": 2.0, "y": 3.1, "kind": "biohazard"},
                    {"x": 9.0, "y": 9.0, "kind": "flammable"}],
        "path": [[0.0, 0.0], [4.0, 0.0]]})
    s = score_floor_plan(ans, victims, hazards, [[0.0, 0.0], [4.0, 0.0]])
    assert s.victims.matched == 2 and s.victims.label_errors == 1
    assert s.victims.mean_error_m == pytest.approx((0.5 + 0.2) / 2)
    assert s.hazards.matched == 1 and s.hazards.extra == 1 and s.hazards.label_errors == 1
    assert s.errors == 3
    assert s.path_error_m == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("bad", [
    {"victims": [{"x": 1.0, "y": 2.0, "status": "unsure"}]},
    {"hazards": [{"x": 1.0, "y": 2.0}]},
    {"victims": [{"x": math.nan, "y": 2.0, "status": "alive"}]},
    {"path": [[1.0]]},
    {"victims": [], "colour": "red"},
])
def test_malformed_floor_plan_answers_refused(bad: dict[str, object]) -> None:
    tm = TaskManager(content=DefaultTaskContent(seed=0))
    p = tm.start(0.0, "floor_plan")
    got, err = tm.answer(1.0, bad)
    assert got is None and err is not None and "malformed floor-plan answer" in err
    assert tm.current is p
    assert tm.answer(2.0, {"victims": [], "hazards": [], "path": []}) == (p, None)
    assert tm.current is None


def test_randomise_placements_deterministic_and_in_area() -> None:
    arena = load_arena("usar_office")
    a1 = randomise_placements(arena, np.random.default_rng(4))
    a2 = randomise_placements(arena, np.random.default_rng(4))
    a3 = randomise_placements(arena, np.random.default_rng(5))
    assert placements_of(a1) == placements_of(a2) != placements_of(a3)
    assert placements_of(arena) != placements_of(a1)  # the input arena is untouched
    world = arena.world
    items: list[Victim | Hazard] = [*a1.scenario.victims, *a1.scenario.hazards]
    for item in items:
        wp = arena.scenario.waypoints[str(item.area)]
        assert math.hypot(item.x - wp.x, item.y - wp.y) <= 3.0 + 1e-9
        assert world.value_at(item.x, item.y) == 0  # on a free cell
    assert [v.status for v in a1.scenario.victims] == [v.status for v in arena.scenario.victims]
    assert a1.world is arena.world


def test_floor_plan_prompt_names_its_area() -> None:
    arena = load_arena("usar_office")
    tm = TaskManager(content=DefaultTaskContent(seed=0, arena=arena))
    p = tm.start(0.0, "floor_plan", "floor_plan_C")
    assert p.to_dict()["content"]["area"] == "C"
