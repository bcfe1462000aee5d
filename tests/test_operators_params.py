"""Operator parameters and the population sampler: validation, documentation, determinism."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ValidationError

from ocu_server.operators.params import OperatorParams, TeleopSkill
from ocu_server.operators.population import (
    Bernoulli,
    Choice,
    Normal,
    PopulationModel,
    participant_seed,
)


def _leaf_fields(model: type[BaseModel], prefix: str = "") -> list[tuple[str, str | None]]:
    out: list[tuple[str, str | None]] = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out.extend(_leaf_fields(ann, f"{prefix}{name}."))
        else:
            out.append((f"{prefix}{name}", info.description))
    return out


def test_operators_params_every_field_is_described() -> None:
    fields = _leaf_fields(OperatorParams)
    assert len(fields) > 40
    for path, desc in fields:
        assert desc, f"{path} has no description"


def test_operators_params_defaults_and_validation() -> None:
    p = OperatorParams()
    assert p.teleop.speed_mps <= 0.4
    # a card: Shepard & Metzler's 1 s intercept + 60 deg/s rotation (method-independent)
    at = p.attention
    assert at.card_base_s == 1.0 and at.rotation_rate_deg_s == 60.0
    with pytest.raises(ValidationError):
        TeleopSkill(speed_mps=0.5)  # faster than the robot
    with pytest.raises(ValidationError):
        OperatorParams.model_validate({"teleop": {"no_such_field": 1}})


def test_operators_population_is_deterministic_and_varied() -> None:
    pop = PopulationModel()
    a, b = pop.sample(7), pop.sample(7)
    assert a == b
    people = [pop.sample(s) for s in range(12)]
    speeds = {p.teleop.speed_mps for p in people}
    assert len(speeds) == 12
    prefs = {p.switching.preferred_loa for p in people}
    assert prefs == {"autonomy", "teleoperation"}
    for p in people:  # truncation bounds hold
        assert 0.25 <= p.teleop.speed_mps <= 0.4
        assert 30.0 <= p.attention.rotation_rate_deg_s <= 120.0
    assert pop.participants(3, seed=5) == pop.participants(3, seed=5)
    assert pop.participants(3, seed=5) != pop.participants(3, seed=6)
    assert participant_seed(5, 0) != participant_seed(5, 1)


def test_operators_population_streams_are_per_parameter() -> None:
    """Changing one distribution leaves every other parameter of a participant unchanged."""
    base = PopulationModel()
    dists = dict(base.distributions)
    dists["teleop.speed_mps"] = Normal(mean=0.3, sd=0.01, low=0.2, high=0.4)
    changed = PopulationModel(distributions=dists)
    a, b = base.sample(3), changed.sample(3)
    assert a.teleop.speed_mps != b.teleop.speed_mps
    assert a.model_dump(exclude={"teleop": {"speed_mps"}}) == b.model_dump(
        exclude={"teleop": {"speed_mps"}})


def test_operators_population_rejects_unknown_paths_and_draws_kinds() -> None:
    with pytest.raises(ValidationError):
        PopulationModel(distributions={"teleop.warp_speed": Normal(mean=1.0, sd=0.1)})
    with pytest.raises(ValidationError):
        PopulationModel(distributions={"teleop": Normal(mean=1.0, sd=0.1)})
    with pytest.raises(ValidationError):
        Normal(mean=2.0, sd=1.0, low=0.0, high=1.0)
    pop = PopulationModel(distributions={
        "attention.drive_during_task": Bernoulli(p=1.0),
        "switching.preferred_loa": Choice(options=["teleoperation"]),
        "attention.items_per_series": Normal(mean=10.0, sd=2.0, low=5.0, high=15.0),
    })
    p = pop.sample(1)
    assert p.attention.drive_during_task is True
    assert p.switching.preferred_loa == "teleoperation"
    assert isinstance(p.attention.items_per_series, int)
    assert 5 <= p.attention.items_per_series <= 15
    # round-trips through JSON (a study file can hold a population)
    assert PopulationModel.model_validate_json(pop.model_dump_json()).sample(1) == p
