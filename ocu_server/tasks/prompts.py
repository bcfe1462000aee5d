"""Secondary-task prompts: triggered when the robot enters a ``secondary_task`` region.

This is the generic prompt/answer bookkeeping the Trial needs (start, answer, duration); the task
contents (mental-rotation cards, floor-plan annotation) plug in on top of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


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

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "kind": self.kind, "region": self.region,
                "t_start": self.t_start, "choices": list(self.choices)}


class TaskManager:
    """Starts a prompt on entry to a task region (re-armed once the robot has left it) and
    closes it on the operator's answer. At most one prompt is open at a time."""

    def __init__(self) -> None:
        self.current: TaskPrompt | None = None
        self.history: list[TaskPrompt] = []
        self._inside: set[str] = set()
        self._count = 0

    def on_regions(self, t: float, task_regions: dict[str, str]) -> TaskPrompt | None:
        """Feed the task regions the robot is in now (name -> task kind); returns a new prompt."""
        entered = [n for n in task_regions if n not in self._inside]
        self._inside = set(task_regions)
        if not entered or self.current is not None:
            return None
        return self.start(t, task_regions[entered[0]], entered[0])

    def start(self, t: float, kind: str, region: str | None = None) -> TaskPrompt:
        """Start a prompt (also used for an experimenter's manual trigger)."""
        self._count += 1
        prompt = TaskPrompt(id=f"task-{self._count}", kind=kind, region=region, t_start=t)
        self.current = prompt
        self.history.append(prompt)
        return prompt

    def answer(self, t: float, answer: dict[str, Any]) -> tuple[TaskPrompt | None, str | None]:
        """Record an answer; returns (closed prompt, None) or (None, reason it was refused)."""
        if self.current is None:
            return None, "no secondary task is open"
        pid = answer.get("id")
        if pid is not None and pid != self.current.id:
            return None, f"answer is for {pid!r} but the open task is {self.current.id!r}"
        prompt = self.current
        prompt.answers.append(dict(answer))
        prompt.t_end = t
        self.current = None
        return prompt, None
