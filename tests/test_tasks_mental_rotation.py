"""Mental-rotation cards: figure geometry, chirality, seeding, and the TaskManager flow."""

from __future__ import annotations

import numpy as np
import pytest

from ocu_server.tasks.mental_rotation import (
    MentalRotationConfig,
    card_truth,
    is_rotation_of,
    lattice_rotations,
    make_figure,
    make_series,
    mirror,
)
from ocu_server.tasks.prompts import DefaultTaskContent, TaskManager


def test_lattice_rotations_are_the_24_proper_ones() -> None:
    r = lattice_rotations()
    assert r.shape == (24, 3, 3)
    assert np.allclose(np.linalg.det(r), 1.0)
    assert len({m.tobytes() for m in r}) == 24


@pytest.mark.parametrize("seed", range(20))
def test_figure_is_a_chiral_chain(seed: int) -> None:
    rng = np.random.default_rng(seed)
    bends = 3 + seed % 2
    fig = make_figure(rng, 10, bends)
    assert fig.shape == (10, 3)
    assert len(np.unique(fig, axis=0)) == 10
    steps = np.diff(fig, axis=0)
    assert np.all(np.abs(steps).sum(axis=1) == 1)  # face-adjacent unit steps
    changes = int(np.sum(np.any(steps[1:] != steps[:-1], axis=1)))
    assert changes == bends
    assert not is_rotation_of(fig, mirror(fig))  # the mirror is not a rotation
    for rot in lattice_rotations()[[0, 5, 13]]:
        assert is_rotation_of(fig, fig @ rot.T + np.array([3, -2, 7]))


def test_planar_figure_is_its_own_mirror() -> None:
    # An L in a plane: mirror == rotation, which is why the generator rejects planar figures.
    fig = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0]])
    assert is_rotation_of(fig, mirror(fig))


def test_series_has_5_same_5_mirror_and_proper_views() -> None:
    cards = make_series(np.random.default_rng(3))
    assert len(cards) == 10
    truths = [card_truth(c) for c in cards]
    assert truths.count("same") == 5 and truths.count("different") == 5
    for c in cards:
        for side in ("a", "b"):
            r = np.asarray(c[side]["rotation"])
            assert np.allclose(r @ r.T, np.eye(3), atol=1e-8)
            assert np.isclose(np.linalg.det(r), 1.0)
        assert "truth" not in c and "same" not in c  # no answer key in the browser data


def test_series_seeded() -> None:
    a = make_series(np.random.default_rng(11))
    b = make_series(np.random.default_rng(11))
    c = make_series(np.random.default_rng(12))
    assert a == b and a != c
    content = DefaultTaskContent(seed=5)
    s1 = content.make("mental_rotation", None, 1, 0.0)
    s2 = content.make("mental_rotation", None, 2, 0.0)
    assert s1 is not None and s2 is not None and s1.content != s2.content
    assert DefaultTaskContent(seed=5).make("mental_rotation", None, 1, 0.0) == s1


def test_custom_series_size() -> None:
    cards = make_series(np.random.default_rng(0), MentalRotationConfig(n_same=2, n_mirror=1))
    assert sorted(card_truth(c) for c in cards) == ["different", "same", "same"]


def _manager() -> TaskManager:
    return TaskManager(content=DefaultTaskContent(seed=1))


def test_prompt_carries_cards_and_closes_after_the_series() -> None:
    tm = _manager()
    p = tm.start(10.0, "mental_rotation", "secondary_task")
    d = p.to_dict()
    assert d["n_items"] == 10 and len(d["content"]["cards"]) == 10
    for i in range(9):
        got, err = tm.answer(11.0 + i, {"id": p.id, "item": i, "response": "same"})
        assert err is None and got is p and tm.current is p and p.t_end is None
    got, err = tm.answer(30.0, {"item": 9, "response": "different"})
    assert err is None and tm.current is None and p.t_end == 30.0
    assert len(p.answers) == 10


@pytest.mark.parametrize("answer, reason", [
    ({"item": 0}, "malformed card answer"),
    ({"item": 0, "response": "maybe"}, "malformed card answer"),
    ({"item": 10, "response": "same"}, "out of range"),
    ({"item": -1, "response": "same"}, "malformed"),
    ({"responses": ["same"] * 3}, "3 responses"),
    ({"id": "task-9", "item": 0, "response": "same"}, "open task is"),
    ({"end": "yes"}, "malformed end"),
])
def test_malformed_answers_are_refused(answer: dict[str, object], reason: str) -> None:
    tm = _manager()
    p = tm.start(0.0, "mental_rotation")
    got, err = tm.answer(1.0, answer)
    assert got is None and err is not None and reason in err
    assert tm.current is p and p.answers == [] and not p.answered


def test_duplicate_card_and_end() -> None:
    tm = _manager()
    p = tm.start(0.0, "mental_rotation")
    assert tm.answer(1.0, {"item": 2, "response": "same"})[1] is None
    got, err = tm.answer(2.0, {"item": 2, "response": "different"})
    assert got is None and err is not None and "already answered" in err
    got, err = tm.answer(3.0, {"end": True})
    assert err is None and tm.current is None and p.ended_early and p.t_end == 3.0


def test_series_answer_and_legacy_prompt() -> None:
    tm = _manager()
    p = tm.start(0.0, "mental_rotation")
    assert tm.answer(5.0, {"responses": ["same"] * 10}) == (p, None)
    assert tm.current is None
    legacy = TaskManager()
    q = legacy.start(0.0, "mental_rotation")
    assert "content" not in q.to_dict()
    assert legacy.answer(1.0, {"id": q.id, "answer": "same"}) == (q, None)
    assert legacy.current is None
