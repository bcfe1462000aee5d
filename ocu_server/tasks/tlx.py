"""NASA Task Load Index (Hart & Staveland 1988): six 0-100 scales in steps of 5, the raw TLX
(mean of the six ratings) and the weighted TLX from the 15 pairwise comparisons (each scale's
weight = how often it was chosen as the bigger contributor; weights sum to 15).
"""

from __future__ import annotations

import itertools
from typing import Any, Literal, Self

from pydantic import BaseModel, ConfigDict, ValidationError, field_validator, model_validator

__all__ = [
    "TLX_PAIRS",
    "TLX_SCALES",
    "TlxAnswer",
    "TlxError",
    "TlxPair",
    "TlxScore",
    "parse_tlx",
    "tlx_form",
]

Scale = Literal["mental", "physical", "temporal", "performance", "effort", "frustration"]

TLX_SCALES: dict[str, dict[str, str]] = {
    "mental": {"title": "Mental Demand", "question": "How mentally demanding was the task?",
               "low": "Very Low", "high": "Very High"},
    "physical": {"title": "Physical Demand",
                 "question": "How physically demanding was the task?",
                 "low": "Very Low", "high": "Very High"},
    "temporal": {"title": "Temporal Demand",
                 "question": "How hurried or rushed was the pace of the task?",
                 "low": "Very Low", "high": "Very High"},
    "performance": {"title": "Performance",
                    "question": "How successful were you in accomplishing what you were asked "
                                "to do?", "low": "Perfect", "high": "Failure"},
    "effort": {"title": "Effort",
               "question": "How hard did you have to work to accomplish your level of "
                           "performance?", "low": "Very Low", "high": "Very High"},
    "frustration": {"title": "Frustration",
                    "question": "How insecure, discouraged, irritated, stressed, and annoyed "
                                "were you?", "low": "Very Low", "high": "Very High"},
}
SCALE_NAMES: tuple[str, ...] = tuple(TLX_SCALES)
TLX_PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(SCALE_NAMES, 2))
"""The 15 pairs (a, b) in a fixed order; the browser may show them shuffled."""
STEP = 5


class TlxError(ValueError):
    """An invalid TLX answer (one line)."""


class TlxPair(BaseModel):
    """One pairwise comparison: which of ``a`` and ``b`` contributed more to the workload."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    a: Scale
    b: Scale
    choice: Scale

    @model_validator(mode="after")
    def _choice_in_pair(self) -> Self:
        if self.a == self.b:
            raise ValueError(f"pair compares {self.a!r} with itself")
        if self.choice not in (self.a, self.b):
            raise ValueError(f"choice {self.choice!r} is not one of the pair "
                             f"({self.a!r}, {self.b!r})")
        return self


class TlxAnswer(BaseModel):
    """Ratings 0..100 in steps of 5 for all six scales; optionally all 15 pairs."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    ratings: dict[Scale, int]
    pairs: list[TlxPair] | None = None

    @field_validator("ratings", mode="before")
    @classmethod
    def _ints(cls, v: Any) -> Any:
        if isinstance(v, dict):
            for k, x in v.items():
                if isinstance(x, bool) or not isinstance(x, int | float):
                    raise ValueError(f"rating {k!r} must be a number, got {x!r}")
                if isinstance(x, float) and not x.is_integer():
                    raise ValueError(f"rating {k!r} = {x} is not a multiple of {STEP}")
            return {k: int(x) for k, x in v.items()}
        return v

    @model_validator(mode="after")
    def _check(self) -> Self:
        missing = [s for s in SCALE_NAMES if s not in self.ratings]
        if missing:
            raise ValueError(f"missing rating(s): {', '.join(missing)}")
        for k, x in self.ratings.items():
            if not 0 <= x <= 100:
                raise ValueError(f"rating {k!r} = {x} is outside 0..100")
            if x % STEP:
                raise ValueError(f"rating {k!r} = {x} is not a multiple of {STEP}")
        if self.pairs is not None:
            seen: set[frozenset[str]] = set()
            for p in self.pairs:
                key = frozenset((p.a, p.b))
                if key in seen:
                    raise ValueError(f"pair ({p.a!r}, {p.b!r}) answered twice")
                seen.add(key)
            if len(seen) != len(TLX_PAIRS):
                absent = [f"{a}/{b}" for a, b in TLX_PAIRS if frozenset((a, b)) not in seen]
                raise ValueError(f"pairwise comparisons incomplete: missing {', '.join(absent)}")
        return self

    def weights(self) -> dict[str, int] | None:
        """Times each scale was chosen (sum 15), or None without pairs."""
        if self.pairs is None:
            return None
        w = dict.fromkeys(SCALE_NAMES, 0)
        for p in self.pairs:
            w[p.choice] += 1
        return w

    def score(self) -> TlxScore:
        raw = sum(self.ratings.values()) / len(SCALE_NAMES)
        w = self.weights()
        weighted: float | None = None
        if w is not None:
            total = 0
            for name, rating in self.ratings.items():
                total += w[name] * rating
            weighted = total / 15.0
        return TlxScore(raw=raw, weighted=weighted, weights=w)


class TlxScore(BaseModel):
    """Raw TLX (0..100) and weighted TLX (0..100, None without pairs)."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    raw: float
    weighted: float | None
    weights: dict[str, int] | None


def parse_tlx(data: object) -> TlxAnswer:
    """Validate a TLX answer dict; raises :class:`TlxError` with one clear line."""
    try:
        return TlxAnswer.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(x) for x in err["loc"])
        msg = str(err["msg"]).removeprefix("Value error, ")
        raise TlxError(f"{loc}: {msg}" if loc else msg) from exc


def tlx_form() -> dict[str, Any]:
    """What the browser needs to render the questionnaire."""
    return {"scales": [{"name": k, **v} for k, v in TLX_SCALES.items()],
            "min": 0, "max": 100, "step": STEP, "pairs": [list(p) for p in TLX_PAIRS]}
