"""Secondary-task prompts: triggered when the robot enters a ``secondary_task`` region.

The generic prompt/answer bookkeeping the Trial needs (start, answer, duration). Task contents
plug in through a :class:`TaskContent` factory (``TaskManager(content=...)`` or
:func:`attach_task_content`): a prompt then carries what the browser renders (``content``) and
stays open until all its items are answered, e.g. the 10 cards of a mental-rotation series.
Without a factory a prompt has no content and closes on the first answer (the legacy
behaviour).

Answers to a prompt with content (``id`` optional, checked when given):
  * mental rotation: ``{"item": i, "response": "same"|"different"}`` one card, or
    ``{"responses": [...]}`` the whole series;
  * floor plan: ``{"victims": [{x, y, status}], "hazards": [{x, y, kind}], "path": [[x, y]]}``;
  * any task: ``{"end": true}`` closes it with the remaining items unanswered (experimenter).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ocu_server.arena.scenario import SecondaryTaskRegion
from ocu_server.tasks.floor_plan import FloorPlanAnswer
from ocu_server.tasks.mental_rotation import CHOICES, MentalRotationConfig, make_series

if TYPE_CHECKING:
    from ocu_server.arena import Arena

__all__ = [
    "DefaultTaskContent",
    "TaskAnswerError",
    "TaskContent",
    "TaskManager",
    "TaskPrompt",
    "TaskSpec",
    "attach_task_content",
    "parse_task_answer",
]

TASK_STREAM = 0x7A5C
"""Spawn-key tag of the task-content random streams (independent of the Trial's streams)."""


class TaskAnswerError(ValueError):
    """A malformed or out-of-place answer (one line; the prompt is unchanged)."""


@dataclass(frozen=True)
class TaskSpec:
    """What a prompt shows and how many answers close it."""

    content: dict[str, Any]
    n_items: int = 1
    choices: tuple[str, ...] = ()


class TaskContent(Protocol):
    """Makes the content of the ``index``-th prompt (1-based) of a trial."""

    def make(self, kind: str, region: str | None, index: int, t: float) -> TaskSpec | None: ...


@dataclass
class TaskPrompt:
    """One secondary-task episode (simulated times in s)."""

    id: str
    kind: str
    region: str | None
    t_start: float
    choices: tuple[str, ...] = ("same", "different")
    t_end: float | None = None
    answers: list[dict[str, Any]] = field(default_factory=list)
    content: dict[str, Any] | None = None
    n_items: int = 1
    answered: set[int] = field(default_factory=set)
    ended_early: bool = False

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"id": self.id, "kind": self.kind, "region": self.region,
                               "t_start": self.t_start, "choices": list(self.choices)}
        if self.content is not None:
            out["n_items"] = self.n_items
            out["content"] = self.content
        return out


# -- answers --------------------------------------------------------------------------------
class _A(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)
    id: str | None = None


class ItemAnswer(_A):
    item: int = Field(ge=0)
    response: Literal["same", "different"]


class SeriesAnswer(_A):
    responses: list[Literal["same", "different"]]


class EndAnswer(_A):
    end: Literal[True]


def _first_error(exc: ValidationError) -> str:
    err = exc.errors()[0]
    loc = ".".join(str(x) for x in err["loc"])
    msg = str(err["msg"]).removeprefix("Value error, ")
    return f"{loc}: {msg}" if loc else msg


def parse_task_answer(prompt: TaskPrompt, answer: dict[str, Any]) -> set[int]:
    """The items an answer covers (empty for ``end``); raises :class:`TaskAnswerError`."""
    if not isinstance(answer, dict):
        raise TaskAnswerError("an answer must be an object")
    if answer.get("end") is not None:
        try:
            EndAnswer.model_validate(answer)
        except ValidationError as exc:
            raise TaskAnswerError(f"malformed end: {_first_error(exc)}") from exc
        return set()
    if prompt.kind == "mental_rotation":
        if "responses" in answer:
            try:
                series = SeriesAnswer.model_validate(answer)
            except ValidationError as exc:
                raise TaskAnswerError(f"malformed series answer: {_first_error(exc)}") from exc
            if len(series.responses) != prompt.n_items:
                raise TaskAnswerError(f"series answer has {len(series.responses)} responses, "
                                      f"the series has {prompt.n_items} cards")
            if prompt.answered:
                raise TaskAnswerError("a series answer after single-card answers")
            return set(range(prompt.n_items))
        try:
            item = ItemAnswer.model_validate(answer)
        except ValidationError as exc:
            raise TaskAnswerError(f"malformed card answer (want item, response): "
                                  f"{_first_error(exc)}") from exc
        if item.item >= prompt.n_items:
            raise TaskAnswerError(f"item {item.item} out of range 0..{prompt.n_items - 1}")
        if item.item in prompt.answered:
            raise TaskAnswerError(f"card {item.item} is already answered")
        return {item.item}
    if prompt.kind == "floor_plan":
        try:
            FloorPlanAnswer.model_validate(answer)
        except ValidationError as exc:
            raise TaskAnswerError(f"malformed floor-plan answer: {_first_error(exc)}") from exc
        return {0}
    return {0}


# -- content ---------------------------------------------------------------------------------
class DefaultTaskContent:
    """Mental-rotation series and floor-plan forms, seeded per trial and prompt.

    The ``index``-th prompt draws from ``SeedSequence(seed, spawn_key=(TASK_STREAM, index))``,
    so the same trial seed always shows the same cards. A floor-plan prompt names the ``area``
    to annotate (the region's ``on_leg_from`` waypoint; None = all).
    """

    def __init__(self, seed: int, arena: Arena | None = None,
                 mental_rotation: MentalRotationConfig | None = None) -> None:
        self.seed = int(seed)
        self.arena = arena
        self.mental_rotation = mental_rotation or MentalRotationConfig()

    def rng(self, index: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence(self.seed,
                                                            spawn_key=(TASK_STREAM, index)))

    def make(self, kind: str, region: str | None, index: int, t: float) -> TaskSpec | None:
        if kind == "mental_rotation":
            cards = make_series(self.rng(index), self.mental_rotation)
            return TaskSpec(content={"cards": cards}, n_items=len(cards), choices=CHOICES)
        if kind == "floor_plan":
            area: str | None = None
            if self.arena is not None and region is not None:
                for r in self.arena.scenario.regions:
                    if r.name == region and r.kind == "secondary_task":
                        area = r.on_leg_from
            return TaskSpec(content={"area": area, "statuses": ["alive", "dead"],
                                     "hazard_kinds": ["radiation", "flammable", "biohazard"]},
                            n_items=1)
        return None


class _HasTasks(Protocol):
    tasks: TaskManager
    seed: int
    arena: Arena
    route_index: int


def attach_task_content(trial: _HasTasks, content: TaskContent | None = None) -> TaskContent:
    """Give a Trial's TaskManager the default content (seeded by the trial's seed) and the
    arena's region rules (``on_leg_from``, ``trigger``, judged from the trial's route
    progress). Call it right after constructing the Trial, before its first step."""
    c = content if content is not None else DefaultTaskContent(trial.seed, trial.arena)
    trial.tasks.content = c
    trial.tasks.set_route(trial.arena, lambda: trial.route_index)
    return c


class TaskManager:
    """Starts a prompt on entry to a task region (re-armed once the robot has left it) and
    closes it once it is answered. At most one prompt is open at a time."""

    def __init__(self, content: TaskContent | None = None) -> None:
        self.current: TaskPrompt | None = None
        self.history: list[TaskPrompt] = []
        self.content = content
        self._inside: set[str] = set()
        self._count = 0
        self._regions: dict[str, SecondaryTaskRegion] = {}
        self._route: list[str] = []
        self._route_index: Callable[[], int] | None = None
        self._fired: set[tuple[str, int]] = set()

    def set_route(self, arena: Arena, route_index: Callable[[], int]) -> None:
        """Apply the arena's region rules: a region with ``on_leg_from`` only triggers on the
        route leg that starts at that waypoint; ``trigger`` ``each_leg`` at most once per leg,
        ``first_entry`` once per trial, ``each_entry`` on every entry. ``route_index()`` = index
        of the next route waypoint."""
        self._regions = {r.name: r for r in arena.scenario.regions
                         if isinstance(r, SecondaryTaskRegion)}
        self._route = list(arena.scenario.route)
        self._route_index = route_index

    def _eligible(self, name: str) -> tuple[bool, tuple[str, int]]:
        region = self._regions.get(name)
        if region is None or self._route_index is None:
            return True, (name, -1 - self._count)
        idx = self._route_index()
        if region.on_leg_from is not None:
            leg_from = self._route[idx - 1] if 1 <= idx <= len(self._route) else None
            if leg_from != region.on_leg_from:
                return False, (name, idx)
        if region.trigger == "each_entry":
            return True, (name, -1 - self._count)
        key = (name, idx if region.trigger == "each_leg" else -1)
        return key not in self._fired, key

    def on_regions(self, t: float, task_regions: dict[str, str]) -> TaskPrompt | None:
        """Feed the task regions the robot is in now (name -> task kind); returns a new prompt."""
        entered = [n for n in task_regions if n not in self._inside]
        self._inside = set(task_regions)
        if not entered or self.current is not None:
            return None
        for name in entered:
            ok, key = self._eligible(name)
            if ok:
                self._fired.add(key)
                return self.start(t, task_regions[name], name)
        return None

    def start(self, t: float, kind: str, region: str | None = None) -> TaskPrompt:
        """Start a prompt (also used for an experimenter's manual trigger)."""
        self._count += 1
        prompt = TaskPrompt(id=f"task-{self._count}", kind=kind, region=region, t_start=t)
        spec = self.content.make(kind, region, self._count, t) if self.content else None
        if spec is not None:
            prompt.content = spec.content
            prompt.n_items = spec.n_items
            prompt.choices = spec.choices
        self.current = prompt
        self.history.append(prompt)
        return prompt

    def answer(self, t: float, answer: dict[str, Any]) -> tuple[TaskPrompt | None, str | None]:
        """Record an answer; returns (prompt, None) when accepted (the prompt is closed once all
        its items are answered or on ``end``) or (None, reason it was refused)."""
        if self.current is None:
            return None, "no secondary task is open"
        pid = answer.get("id") if isinstance(answer, dict) else None
        if pid is not None and pid != self.current.id:
            return None, f"answer is for {pid!r} but the open task is {self.current.id!r}"
        prompt = self.current
        if prompt.content is None:
            prompt.answers.append(dict(answer))
            prompt.t_end = t
            self.current = None
            return prompt, None
        try:
            items = parse_task_answer(prompt, answer)
        except TaskAnswerError as exc:
            return None, str(exc)
        prompt.answers.append(dict(answer))
        prompt.answered |= items
        if not items:
            prompt.ended_early = len(prompt.answered) < prompt.n_items
        if not items or len(prompt.answered) >= prompt.n_items:
            prompt.t_end = t
            self.current = None
        return prompt, None
