"""Simulated participants for headless studies: an operator wrapper that works through the
secondary tasks (mental-rotation cards timed and judged by the person's task model, the floor
plan from the true placements with position noise). NASA-TLX of simulated participants comes
from :mod:`ocu_server.operators.workload` (modelled from what happened) or is missing.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from ocu_server.arena import Arena
from ocu_server.experiment.metrics import trial_metrics
from ocu_server.experiment.store import Store
from ocu_server.operators.base import Operator
from ocu_server.operators.params import Attention
from ocu_server.operators.task_model import card_angle_deg, card_time_s, judge
from ocu_server.operators.workload import modelled_tlx
from ocu_server.tasks.mental_rotation import CHOICES, card_truth
from ocu_server.trial.types import Event, OperatorInput, TrialState

__all__ = ["TLX_MODES", "TaskAnsweringOperator", "TlxMode", "save_simulated_tlx"]


class TaskAnsweringOperator:
    """Wraps a driving operator; answers task prompts itself (the inner operator's own task
    answers are dropped). Card times and errors come from the person's ``attention`` model
    (:mod:`ocu_server.operators.task_model`: angle-dependent time with per-card variance, error
    rate); ``card_s`` / ``error_rate`` override them with a fixed time per card (s) / error
    rate (tests). Floor-plan marks get Gaussian noise ``mark_sd_m`` (m)."""

    def __init__(self, inner: Operator, arena: Arena, rng: np.random.Generator,
                 card_s: float | None = None, error_rate: float | None = None,
                 mark_sd_m: float = 0.3, attention: Attention | None = None) -> None:
        self.inner = inner
        self.name = f"{inner.name}+tasks"
        self.arena = arena
        self.rng = rng
        at = attention if attention is not None else Attention()
        if error_rate is not None:
            at = at.model_copy(update={"error_rate": error_rate})
        self.attention = at
        self.card_s, self.mark_sd_m = card_s, mark_sd_m
        self._queue: list[tuple[float, dict[str, Any]]] = []
        self._path: list[list[float]] = []

    def _plan(self, t: float, prompt: dict[str, Any]) -> None:
        pid = prompt["id"]
        content = prompt.get("content") or {}
        if prompt.get("kind") == "mental_rotation" and "cards" in content:
            t_done = t + (self.attention.start_delay_s if self.card_s is None else 0.0)
            for i, card in enumerate(content["cards"]):
                resp = judge(self.attention, card_truth(card), CHOICES, self.rng)
                t_done += (self.card_s if self.card_s is not None
                           else card_time_s(self.attention, card_angle_deg(card), self.rng))
                self._queue.append((t_done, {"id": pid, "item": i, "response": resp}))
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
            self._queue.append((t + (self.card_s if self.card_s is not None else card_time_s(
                self.attention, None, self.rng)), {"id": pid, "end": True}))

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


TlxMode = Literal["model", "none"]
TLX_MODES: tuple[str, ...] = ("model", "none")


def save_simulated_tlx(store: Store, trial_id: int, mode: TlxMode = "model") -> bool:
    """The NASA-TLX of a simulated participant's finished trial: with ``mode`` "model" the
    workload model's ratings (:func:`ocu_server.operators.workload.modelled_tlx`, from the
    trial's own metrics, no randomness) are stored; with "none" nothing (TLX missing).
    Baseline trials (the task alone, no driving) get none. Returns whether one was stored."""
    if mode == "none":
        return False
    if mode != "model":
        raise ValueError(f"unknown TLX mode {mode!r}; choose one of {', '.join(TLX_MODES)}")
    log = store.load_log(trial_id)
    if log.trial.kind == "baseline":
        return False
    store.save_tlx(trial_id, modelled_tlx(trial_metrics(log)))
    return True
