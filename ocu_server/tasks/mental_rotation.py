"""The mental-rotation secondary task: series of cards, each two Shepard-Metzler cube figures.

A figure is a chain of unit cubes on the integer lattice (``n_cubes`` cubes, ``n_bends`` bends,
every bend a right angle, not planar, chiral). On a card the right figure is either the same
figure or its mirror image; each side is shown under its own 3D view rotation (the browser draws
a unit cube at ``rotation @ (cube - centre)`` for each cube). Frames: figure coordinates are
unitless lattice units; rotation matrices are proper (det +1), row-major 3 x 3.

Whether a card is "same" is decided from the geometry alone (:func:`card_truth`): the right
figure is a rotation of the left one up to translation. The generator guarantees that a mirror
card is never a rotation (chirality checked against all 24 lattice rotations).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

__all__ = [
    "CHOICES",
    "MentalRotationConfig",
    "SeriesScore",
    "card_truth",
    "is_rotation_of",
    "lattice_rotations",
    "make_figure",
    "make_series",
    "mirror",
    "score_series",
]

CHOICES: tuple[str, str] = ("same", "different")
IntArray = npt.NDArray[np.int64]
FloatArray = npt.NDArray[np.float64]


class MentalRotationConfig(BaseModel):
    """A series: ``n_same`` + ``n_mirror`` cards (default 5 + 5, as in the 2017 study)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_same: int = Field(default=5, ge=0, le=50)
    n_mirror: int = Field(default=5, ge=0, le=50)
    n_cubes: int = Field(default=10, ge=6, le=20)
    min_bends: int = Field(default=3, ge=2, le=6)
    max_bends: int = Field(default=4, ge=2, le=6)
    angles_deg: tuple[float, ...] = Field(
        default=(60.0, 90.0, 120.0, 150.0, 180.0), min_length=1,
        description="rotation angles (deg) between the two views of a card, about a random axis")


@lru_cache(maxsize=1)
def lattice_rotations() -> npt.NDArray[np.int64]:
    """The 24 proper rotations of the cube (signed permutation matrices, det +1), 24 x 3 x 3."""
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3), dtype=np.int64)
            m[range(3), perm] = signs
            if round(np.linalg.det(m)) == 1:
                mats.append(m)
    return np.array(mats, dtype=np.int64)


def _canonical(cubes: IntArray) -> bytes:
    """Translation-invariant key of a cube set: shift to min corner, sort rows."""
    c = cubes - cubes.min(axis=0)
    c = c[np.lexsort(c.T[::-1])]
    return bytes(c.astype(np.int64).tobytes())


def _rotation_keys(cubes: IntArray) -> set[bytes]:
    rotated = np.einsum("rij,nj->rni", lattice_rotations(), cubes)
    return {_canonical(r) for r in rotated}


def is_rotation_of(a: npt.ArrayLike, b: npt.ArrayLike) -> bool:
    """Whether cube set ``b`` is a proper rotation (one of the 24) of ``a`` up to translation."""
    ca = np.asarray(a, dtype=np.int64).reshape(-1, 3)
    cb = np.asarray(b, dtype=np.int64).reshape(-1, 3)
    if len(ca) != len(cb):
        return False
    return _canonical(cb) in _rotation_keys(ca)


def mirror(cubes: npt.ArrayLike) -> IntArray:
    """Mirror image (x -> -x)."""
    c = np.array(cubes, dtype=np.int64).reshape(-1, 3)
    c[:, 0] = -c[:, 0]
    return c


_AXES = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]],
                 dtype=np.int64)


def make_figure(rng: np.random.Generator, n_cubes: int = 10, n_bends: int = 3,
                max_tries: int = 1000) -> IntArray:
    """A random Shepard-Metzler figure: ``n_cubes`` lattice cubes in a chain of ``n_bends + 1``
    straight arms at right angles; rejected and redrawn until it does not touch itself, is not
    planar and is chiral (its mirror is not one of its rotations). Returns n_cubes x 3 ints."""
    steps_total = n_cubes - 1
    n_arms = n_bends + 1
    if steps_total < n_arms:
        raise ValueError(f"{n_cubes} cubes cannot make {n_bends} bends")
    for _ in range(max_tries):
        # Split the steps into arms of >= 1 (random composition).
        cuts = np.sort(rng.choice(np.arange(1, steps_total), size=n_arms - 1, replace=False))
        lengths = np.diff(np.concatenate(([0], cuts, [steps_total])))
        d = _AXES[rng.integers(6)]
        dirs = [d]
        for _ in range(n_bends):
            perp = _AXES[np.abs(_AXES @ dirs[-1]) == 0]
            dirs.append(perp[rng.integers(len(perp))])
        moves = np.repeat(np.array(dirs), lengths, axis=0)
        cubes = np.vstack([np.zeros((1, 3), dtype=np.int64), np.cumsum(moves, axis=0)])
        if len(np.unique(cubes, axis=0)) != n_cubes:
            continue  # touches itself
        if np.linalg.matrix_rank(cubes - cubes.mean(axis=0), tol=1e-9) < 3:
            continue  # planar figures are their own mirror images
        if _canonical(mirror(cubes)) in _rotation_keys(cubes):
            continue  # achiral
        return cubes
    raise RuntimeError("could not draw a chiral figure")  # pragma: no cover


def _view(rng: np.random.Generator) -> FloatArray:
    return np.asarray(Rotation.random(random_state=rng).as_matrix(), dtype=np.float64)


def _side(cubes: IntArray, rotation: FloatArray) -> dict[str, Any]:
    return {"cubes": cubes.tolist(), "centre": cubes.mean(axis=0).round(6).tolist(),
            "rotation": rotation.round(9).tolist()}


def make_series(rng: np.random.Generator,
                config: MentalRotationConfig | None = None) -> list[dict[str, Any]]:
    """The cards of one series (browser data, no answer key): ``index``, ``a`` and ``b`` each
    with ``cubes`` (lattice ints), ``centre`` and ``rotation`` (3 x 3). Order, figures and
    rotations come from ``rng``; exactly ``n_same`` cards are rotations and ``n_mirror``
    mirror images."""
    cfg = config if config is not None else MentalRotationConfig()
    kinds = np.array([True] * cfg.n_same + [False] * cfg.n_mirror)
    rng.shuffle(kinds)
    cards: list[dict[str, Any]] = []
    for i, same in enumerate(kinds):
        bends = int(rng.integers(cfg.min_bends, cfg.max_bends + 1))
        fig = make_figure(rng, cfg.n_cubes, bends)
        other = fig if same else mirror(fig)
        r_a = _view(rng)
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = np.deg2rad(float(rng.choice(np.asarray(cfg.angles_deg))))
        r_b = np.asarray(Rotation.from_rotvec(axis * angle).as_matrix(), dtype=np.float64) @ r_a
        cards.append({"index": i, "a": _side(fig, r_a), "b": _side(other, r_b)})
    return cards


def card_truth(card: dict[str, Any]) -> Literal["same", "different"]:
    """The correct answer of a card, from its geometry (the views do not matter)."""
    return "same" if is_rotation_of(card["a"]["cubes"], card["b"]["cubes"]) else "different"


@dataclass(frozen=True)
class SeriesScore:
    """Scores of one series: counts, and time (s) from prompt to the last answer."""

    n_items: int
    answered: int
    correct: int
    errors: int       # wrong answers
    missed: int       # unanswered cards
    time_s: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"n_items": self.n_items, "answered": self.answered, "correct": self.correct,
                "errors": self.errors, "missed": self.missed, "time_s": self.time_s}


def score_series(truth: list[str], responses: dict[int, str], t_start: float,
                 t_end: float | None) -> SeriesScore:
    """Score responses (item index -> "same"/"different") against the truth per card."""
    correct = sum(1 for i, r in responses.items() if 0 <= i < len(truth) and truth[i] == r)
    answered = sum(1 for i in responses if 0 <= i < len(truth))
    return SeriesScore(n_items=len(truth), answered=answered, correct=correct,
                       errors=answered - correct, missed=len(truth) - answered,
                       time_s=None if t_end is None else round(t_end - t_start, 9))
