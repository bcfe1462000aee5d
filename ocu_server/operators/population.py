"""A population of simulated people: how each operator parameter varies across participants.

:class:`PopulationModel` holds a distribution per parameter, keyed by its dotted path in
:class:`~ocu_server.operators.params.OperatorParams` (e.g. ``"teleop.speed_mps"``); parameters
without one keep the value of ``base``. :meth:`PopulationModel.sample` turns a participant seed
into one person: the draw is deterministic, and each parameter has its own random stream
(seeded by the participant seed and a CRC of the parameter's path), so adding or changing one
distribution does not change the other parameters of the same participant.
"""

from __future__ import annotations

import zlib
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from ocu_server.operators.params import OperatorParams

_MAX_REJECTIONS = 64


class Normal(BaseModel):
    """Normal(mean, sd) truncated to [low, high] (by rejection); the unit is the parameter's.
    Integer parameters are rounded."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["normal"] = "normal"
    mean: float = Field(description="mean across people, in the parameter's unit")
    sd: float = Field(ge=0.0, description="standard deviation across people, parameter's unit")
    low: float = Field(-np.inf, description="lowest value a person may have")
    high: float = Field(np.inf, description="highest value a person may have")

    @model_validator(mode="after")
    def _bounds(self) -> Normal:
        if not self.low <= self.mean <= self.high:
            raise ValueError(f"mean {self.mean} outside [{self.low}, {self.high}]")
        return self

    def draw(self, rng: np.random.Generator) -> float:
        for _ in range(_MAX_REJECTIONS):
            x = self.mean + self.sd * float(rng.standard_normal())
            if self.low <= x <= self.high:
                return x
        return float(np.clip(self.mean + self.sd * float(rng.standard_normal()),
                             self.low, self.high))


class Bernoulli(BaseModel):
    """A yes/no trait: True with probability ``p``."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["bernoulli"] = "bernoulli"
    p: float = Field(ge=0.0, le=1.0, description="share of people for whom it is True")

    def draw(self, rng: np.random.Generator) -> bool:
        return bool(rng.random() < self.p)


class Choice(BaseModel):
    """One of several values (e.g. the preferred LOA) with weights (normalised)."""

    model_config = ConfigDict(extra="forbid")

    kind: Literal["choice"] = "choice"
    options: list[str] = Field(min_length=1, description="the possible values")
    weights: list[float] | None = Field(None, description="relative frequencies; None = equal")

    @model_validator(mode="after")
    def _weights(self) -> Choice:
        if self.weights is not None and (len(self.weights) != len(self.options)
                                         or min(self.weights) < 0 or sum(self.weights) <= 0):
            raise ValueError("weights must be non-negative, one per option, not all zero")
        return self

    def draw(self, rng: np.random.Generator) -> str:
        w = np.asarray(self.weights if self.weights is not None else [1.0] * len(self.options))
        return self.options[int(rng.choice(len(self.options), p=w / w.sum()))]


Distribution = Annotated[Normal | Bernoulli | Choice, Field(discriminator="kind")]


def _n(mean: float, sd: float, low: float, high: float) -> Normal:
    return Normal(mean=mean, sd=sd, low=low, high=high)


def default_distributions() -> dict[str, Distribution]:
    """Spread across people around the defaults; every spread is an assumption (see the
    provenance table of ``docs/operators.md``), none is fitted to the seed study's results."""
    return {
        "teleop.speed_mps": _n(0.36, 0.03, 0.25, 0.4),
        "teleop.reaction_time_s": _n(0.4, 0.1, 0.2, 0.9),
        "teleop.steering_noise": _n(0.08, 0.03, 0.0, 0.2),
        "teleop.lookahead_m": _n(0.6, 0.08, 0.4, 0.9),
        "attention.rotation_rate_deg_s": _n(60.0, 15.0, 30.0, 120.0),
        "attention.card_base_s": _n(1.0, 0.2, 0.5, 2.0),
        "attention.error_rate": _n(0.03, 0.02, 0.0, 0.15),
        "attention.resumption_lag_s": _n(2.0, 0.7, 0.5, 5.0),
        "attention.drive_during_task": Bernoulli(p=0.5),
        "switching.preferred_loa": Choice(options=["autonomy", "teleoperation"]),
        "switching.delegate_for_tasks": Bernoulli(p=0.5),
        "switching.delegate_delay_s": _n(1.5, 0.5, 0.5, 4.0),
        "switching.notice_delay_s": _n(2.0, 0.8, 0.5, 6.0),
        "switching.handback_after_s": _n(5.0, 2.0, 1.0, 15.0),
        "compliance.revert_delay_s": _n(2.5, 0.8, 1.2, 6.0),
        "exploration.detour_rate_per_min": _n(0.3, 0.2, 0.0, 1.2),
        "exploration.detour_distance_m": _n(1.5, 0.4, 0.6, 3.0),
    }


def _field_seed(path: str) -> int:
    return zlib.crc32(path.encode("utf-8"))


class PopulationModel(BaseModel):
    """Distributions of the operator parameters across people; a participant is a seeded draw."""

    model_config = ConfigDict(extra="forbid")

    base: OperatorParams = Field(default_factory=OperatorParams,
                                 description="values of the parameters without a distribution")
    distributions: dict[str, Distribution] = Field(
        default_factory=default_distributions,
        description="dotted parameter path -> its distribution across people")

    @model_validator(mode="after")
    def _paths_exist(self) -> PopulationModel:
        for path in self.distributions:
            _get(self.base.model_dump(), path)
        return self

    def sample(self, participant_seed: int) -> OperatorParams:
        """The parameters of participant ``participant_seed`` (deterministic)."""
        values = self.base.model_dump()
        for path in sorted(self.distributions):
            dist = self.distributions[path]
            rng = np.random.default_rng(np.random.SeedSequence(
                [int(participant_seed) & 0xFFFFFFFF, _field_seed(path)]))
            x: Any = dist.draw(rng)
            if isinstance(_get(values, path), int) and not isinstance(_get(values, path), bool):
                x = round(x)
            _set(values, path, x)
        return OperatorParams.model_validate(values)

    def participants(self, n: int, seed: int = 0) -> list[OperatorParams]:
        """``n`` participants of a study with seed ``seed``: participant ``i`` is
        :meth:`sample` of :func:`participant_seed` ``(seed, i)``."""
        return [self.sample(participant_seed(seed, i)) for i in range(n)]


def participant_seed(study_seed: int, index: int) -> int:
    """The participant seed of participant ``index`` of a study seeded ``study_seed``."""
    ss = np.random.SeedSequence([int(study_seed) & 0xFFFFFFFF, int(index)])
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def _get(values: dict[str, Any], path: str) -> Any:
    node: Any = values
    for part in path.split("."):
        if not isinstance(node, dict) or part not in node:
            raise ValueError(f"unknown operator parameter {path!r}")
        node = node[part]
    if isinstance(node, dict):
        raise ValueError(f"{path!r} is a group of parameters, not one parameter")
    return node


def _set(values: dict[str, Any], path: str, x: Any) -> None:
    *head, last = path.split(".")
    node = values
    for part in head:
        node = node[part]
    node[last] = x
