"""Simulated participants for headless studies: an operator wrapper that works through the
secondary tasks (one mental-rotation card every few seconds with a given error rate, the
floor plan from the true placements with position noise) and a NASA-TLX answer generator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ocu_server.arena import Arena
from ocu_server.operators.base import Operator
from ocu_server.tasks.mental_rotation import card_truth
from ocu_server.tasks.tlx import SCALE_NAMES, TLX_PAIRS
from ocu_server.trial.types import Event, OperatorInput, TrialState

__all__ = ["TaskAnsweringOperator", "simulated_tlx"]


class TaskAnsweringOperator:
    """Wraps a driving operator; answers task prompts itself (the inner operator's own task
    answers are dropped). ``card_s``: seconds per card; ``error_rate``: chance of a wrong
    card answer; floor-plan marks get Gaussian noise ``mark_sd_m`` (m)."""

    def __init__(self, inner: Operator, arena: Arena, rng: np.random.Generator,
                 card_s: float = 3.4, error_rate: float = 0.1, mark_sd_m: float = 0.3) -> None:
        self.inner = inner
        self.name = f"{inner.name}+tasks"
        self.arena = arena
        self.rng = rng
        self.card_s, self.error_rate, self.mark_sd_m = card_s, error_rate, mark_sd_m
        self._queue: list[tuple[float, dict[str, Any]]] = []
        self._path: list[list[float]] = []

    def _plan(self, t: float, prompt: dict[str, Any]) -> None:
        pid = prompt["id"]
        content = prompt.get("content") or {}
        if prompt.get("kind") == "mental_rotation" and "cards" in content:
            for i, card in enumerate(content["cards"]):
                truth = card_truth(card)
                wrong = bool(self.rng.random() < self.error_rate)
                resp = ("different" if truth == "same" else "same") if wrong else truth
                self._queue.append((t + (i + 1) * self.card_s,
                                    {"id": pid, "item": i, "response": resp}))
        elif prompt.get("kind") == "floor_plan":
            area = content.get("area")
            sc = self.arena.scenario

            def noisy(x: float, y: float) -> tuple[float, float]:
                dx, dy = self.rng.normal(0.0, self.mark_sd_m, 2)
                return round(x + float(dx), 3), round(y + float(dy), 3)

            vic = [dict(zip(("x", "y"), noisy(v.x, v.y), strict=True), status=v.status)
                   for v in sc.victims if area is None or v.area == area]
            haz = [dict(zip(("x", "y"), noisy(h.x, h.y), strict=True), kind=h.kind)
                   for h in sc.hazards if area is None or h.area == area]
            path = self._path[:: max(1, len(self._path) // 50)] or [[sc.start.x, sc.start.y]]
            self._queue.append((t + 20.0, {"id": pid, "victims": vic, "hazards": haz,
                                           "path": path}))
        else:
            self._queue.append((t + self.card_s, {"id": pid, "end": True}))

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        self._path.append([round(state.pose.x, 3), round(state.pose.y, 3)])
        for ev in events:
            if ev.type == "task_prompt":
                self._plan(ev.t, ev.data)
        inp = self.inner.act(state, events)
        answer = None
        if self._queue and state.t >= self._queue[0][0] - 1e-9:
            answer = self._queue.pop(0)[1]
        return OperatorInput(teleop=inp.teleop, goal=inp.goal, cancel_goal=inp.cancel_goal,
                             loa=inp.loa, task_answer=answer)


def simulated_tlx(rng: np.random.Generator, mean: float = 40.0, sd: float = 15.0,
                  with_pairs: bool = True) -> dict[str, Any]:
    """A plausible TLX answer: ratings ~ N(mean, sd) rounded to steps of 5, random pairs."""
    ratings = {s: int(np.clip(5 * round(float(rng.normal(mean, sd)) / 5), 0, 100))
               for s in SCALE_NAMES}
    out: dict[str, Any] = {"ratings": ratings}
    if with_pairs:
        out["pairs"] = [{"a": a, "b": b, "choice": a if rng.random() < 0.5 else b}
                        for a, b in TLX_PAIRS]
    return out
