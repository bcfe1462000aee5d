"""Study definitions (loaded from YAML) and counterbalancing.

A study = conditions (control mode + switcher, optionally their own arena), a trial-order design
(all permutations, or a balanced Latin square = Williams design), a training arena with a pass
criterion, an optional baseline trial (the secondary task alone), and a trial time limit (s).
"""

from __future__ import annotations

import itertools
import re
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Any, Literal, Self

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.scans import RecordingConfig
from ocu_server.sim.laser import LaserConfig
from ocu_server.switching import ControlMode
from ocu_server.trial.config import SwitcherKind, TrialConfig

__all__ = [
    "PARTICIPANT_CODE_RE",
    "Baseline",
    "Condition",
    "Design",
    "StudyDefinition",
    "Training",
    "assign_order",
    "check_participant_code",
    "check_study_arenas",
    "load_study",
    "order_table",
    "williams_rows",
]

PARTICIPANT_CODE_RE = re.compile(r"^[A-Za-z0-9_-]{1,32}$")
Design = Literal["all_permutations", "latin_square"]
Name = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Condition(_Model):
    """One experimental condition: a control mode and switcher, optionally its own arena."""

    name: Name
    mode: ControlMode
    switcher: SwitcherKind = "fuzzy"
    arena: str | None = Field(default=None, min_length=1, max_length=1000,
                              description="arena name or path; None = the study's arena")


class Training(_Model):
    """The practice trial, repeated until passed: within ``time_limit_s`` (s) and with at most
    ``max_collisions`` collisions."""

    arena: str = Field(default="training", min_length=1, max_length=1000)
    mode: ControlMode = ControlMode.HI
    switcher: SwitcherKind = "none"
    time_limit_s: float = Field(default=300.0, gt=0.0, le=86400.0)
    max_collisions: int = Field(default=0, ge=0, le=1000)
    max_attempts: int = Field(default=3, ge=1, le=100)


class Baseline(_Model):
    """The secondary task alone (no driving), to compare task time against."""

    task: Literal["mental_rotation", "floor_plan"] = "mental_rotation"
    position: Literal["first", "last"] = Field(
        default="first", description="before the conditions (after training) or after them")


class StudyDefinition(_Model):
    """A study (the YAML file of ``ocu-sim study create``)."""

    name: Name
    description: str = Field(default="", max_length=4000)
    arena: str = Field(default="sim_maze", min_length=1, max_length=1000,
                       description="arena name or path used by conditions without their own")
    conditions: list[Condition] = Field(min_length=1, max_length=8)
    design: Design = "latin_square"
    training: Training | None = Field(default_factory=Training)
    baseline: Baseline | None = None
    trial_time_limit_s: float | None = Field(default=900.0, gt=0.0, le=86400.0)
    localisation: Literal["amcl", "truth"] = "amcl"
    expert_pose: Literal["estimate", "truth"] = Field(
        default="estimate", description="the expert plans from the robot's localisation "
        "estimate (the paper) or, as an ablation, from the true pose")
    laser_rate_hz: Literal[10, 40] = Field(
        default=10, description="robot laser rate, Hz: 10 (default) or the original Hokuyo's "
        "40 (the simulation then runs at 40 Hz: ~1.2x the CPU of a trial in autonomy, "
        "benchmarks/bench_laser_rate.py, and twice the per-tick operator-model calls)")
    seed: int = Field(default=0, ge=0, lt=2**63, description="base of the per-trial seeds")
    recording: RecordingConfig = Field(
        default_factory=RecordingConfig,
        description="what is logged besides samples and events (laser scans, global plans)")

    @model_validator(mode="after")
    def _unique(self) -> Self:
        names = [c.name for c in self.conditions]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate condition name(s): {', '.join(dup)}")
        reserved = {"training", "baseline"} & set(names)
        if reserved:
            raise ValueError(f"reserved condition name(s): {', '.join(sorted(reserved))}")
        return self

    def condition(self, name: str) -> Condition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise StudyError("unknown_condition", f"study {self.name!r} has no condition {name!r}")

    def arena_for(self, condition: Condition) -> str:
        return condition.arena if condition.arena is not None else self.arena

    def trial_config(self, condition: Condition) -> TrialConfig:
        """The TrialConfig of a condition (mode, switcher, time limit, localisation, sensors)."""
        return TrialConfig(mode=condition.mode, switcher=condition.switcher,
                           max_time_s=self.trial_time_limit_s, **self._sensing())

    def training_config(self) -> TrialConfig:
        tr = self.training if self.training is not None else Training()
        return TrialConfig(mode=tr.mode, switcher=tr.switcher, max_time_s=tr.time_limit_s,
                           **self._sensing())

    def _sensing(self) -> dict[str, Any]:
        out: dict[str, Any] = {"localisation": self.localisation,
                               "expert_pose": self.expert_pose}
        if self.laser_rate_hz != 10:
            out.update(sim_rate_hz=40.0, laser=LaserConfig(rate_hz=float(self.laser_rate_hz)))
        return out

    def order_for(self, participant_index: int) -> list[str]:
        """Condition names in the order participant ``participant_index`` (0-based) runs them."""
        idx = assign_order(self.design, participant_index, len(self.conditions))
        return [self.conditions[i].name for i in idx]


def load_study(path: str | Path) -> StudyDefinition:
    """Read and validate a study YAML file; every problem is a one-line ``StudyError`` that
    reads like an arena error: ``file: field: reason (line N)``."""
    from ocu_server.arena.errors import ArenaError
    from ocu_server.arena.yamlio import load_yaml_mapping

    p = Path(path)
    if not p.is_file():
        raise StudyError("bad_study", f"{p}: file: cannot read: "
                         + ("is a folder" if p.is_dir() else "no such file"))
    try:
        doc, node = load_yaml_mapping(p)  # duplicate keys refused, errors with line numbers
    except ArenaError as exc:
        raise StudyError("bad_study", str(exc)) from None
    return parse_study(doc, source=str(p), node=node)


def parse_study(doc: object, source: str = "study", node: yaml.Node | None = None
                ) -> StudyDefinition:
    """Validate a parsed study document (dict); ``node`` (the composed YAML) adds line numbers
    to the error."""
    try:
        return StudyDefinition.model_validate(doc)
    except ValidationError as exc:
        raise StudyError("bad_study", _error_text(source, exc, node)) from None


def _error_text(source: str, exc: ValidationError, node: yaml.Node | None) -> str:
    """``file: conditions[1].mode: reason (line N) [+k more error(s)]``."""
    from ocu_server.arena.yamlio import line_of

    errors = exc.errors()
    err = errors[0]
    parts = [x for x in err["loc"] if not (isinstance(x, str) and x.startswith("function-"))]
    field = ""
    for x in parts:
        field += f"[{x}]" if isinstance(x, int) else (f".{x}" if field else str(x))
    kind = err.get("type", "")
    if kind == "missing":
        reason = "missing required field"
        line = line_of(node, parts[:-1]) if len(parts) > 1 else None
    else:
        reason = ("unknown field (not allowed here)" if kind == "extra_forbidden"
                  else str(err.get("msg", "invalid")).removeprefix("Value error, "))
        line = line_of(node, parts) if parts else None
    if line is not None:
        reason += f" (line {line})"
    if len(errors) > 1:
        reason += f" [+{len(errors) - 1} more error(s)]"
    return f"{source}: {field or 'study'}: {' '.join(reason.split())}"


def check_study_arenas(definition: StudyDefinition) -> None:
    """Load every arena the study uses (its own, the conditions', the training's), so that a
    misspelt arena is refused when the study is created, not at trial 2 of a batch."""
    from ocu_server.arena import ArenaError, load_arena

    names = [("arena", definition.arena)]
    names += [(f"conditions[{i}].arena", c.arena) for i, c in enumerate(definition.conditions)
              if c.arena is not None]
    if definition.training is not None:
        names.append(("training.arena", definition.training.arena))
    seen: set[str] = set()
    for field, name in names:
        if name in seen:
            continue
        seen.add(name)
        try:
            load_arena(name)
        except ArenaError as exc:
            raise StudyError("bad_study", f"study {definition.name!r}: {field}: {exc}") from None


def check_participant_code(code: str) -> str:
    """A participant is a pseudonymous code (letters, digits, ``_``, ``-``; 1-32), never a name."""
    if not isinstance(code, str) or not PARTICIPANT_CODE_RE.fullmatch(code):
        raise StudyError("bad_participant_code",
                         f"participant code {code!r} must match {PARTICIPANT_CODE_RE.pattern} "
                         "(a pseudonymous code, never a name)")
    return code


# -- counterbalancing ----------------------------------------------------------------------
@lru_cache(maxsize=32)
def williams_rows(k: int) -> tuple[tuple[int, ...], ...]:
    """A balanced Latin square (Williams design) over conditions 0..k-1.

    Every condition appears once per position and every ordered pair of conditions is adjacent
    equally often: k rows for even k, 2k rows (each row and its reverse) for odd k. Built from
    the zig-zag first row 0, 1, k-1, 2, k-2, ... shifted cyclically (no library has this).
    """
    if k < 1:
        raise ValueError("k must be >= 1")
    first = [0]
    lo, hi = 1, k - 1
    while len(first) < k:
        first.append(lo)
        lo += 1
        if len(first) < k:
            first.append(hi)
            hi -= 1
    rows = [tuple((c + r) % k for c in first) for r in range(k)]
    if k % 2 == 1 and k > 1:
        rows += [tuple(reversed(row)) for row in rows]
    return tuple(rows)


def order_table(design: Design, k: int) -> tuple[tuple[int, ...], ...]:
    """All orders of the design, in assignment sequence."""
    if design == "all_permutations":
        return tuple(itertools.permutations(range(k)))
    if design == "latin_square":
        return williams_rows(k)
    raise ValueError(f"unknown design {design!r}")


def assign_order(design: Design, participant_index: int, k: int) -> list[int]:
    """Condition indices for participant ``participant_index`` (0-based): row index mod the
    number of rows of the design (deterministic)."""
    if participant_index < 0:
        raise ValueError("participant_index must be >= 0")
    rows = order_table(design, k)
    return list(rows[participant_index % len(rows)])
