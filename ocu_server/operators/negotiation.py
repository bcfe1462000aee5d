"""Simulated operators' answers to a negotiating switcher's offers (NEMICS).

Wraps any :class:`~ocu_server.operators.base.Operator` (the hook :func:`with_negotiation`; it
returns the operator unchanged when the trial's switcher does not negotiate). When the OCU shows
an AI offer (``state.negotiation``: ``phase`` active, an ``ai_offer``, no human offer yet) the
operator answers once per negotiation, after a latency, ``accept`` or ``refuse``.

Parameters (stated assumptions; none is taken from a study's results):

- latency: log-normal, median ``latency_median_s`` = 1.5 s, log-sd 0.4 — reading a two-tile
  display and pressing one of two buttons: a two-choice reaction time (~0.35-0.5 s, Hick-Hyman)
  plus noticing the tile while driving (the tile is in peripheral view; assumption ~1 s);
- acceptance: an offer of autonomy while the operator's attention is on the secondary task is
  accepted with ``p_accept_busy`` = 0.9 (they want the robot to drive); any other offer with
  ``p_accept`` = 0.5 (no information on how operators weigh the AI's judgement: indifference);
- ``p_ignore`` = 0.0: the chance the operator does not answer at all (then the deadline
  decides).

The wrapped operator's own LOA presses still happen; in a negotiation they are offers, and a
press of the LOA the operator is already offering is not repeated while the offer stands.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.operators.base import Operator
from ocu_server.trial.types import Event, OperatorInput, TrialState


class NegotiationParams(BaseModel):
    """How a simulated operator answers offers (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    latency_median_s: float = Field(1.5, gt=0.0)
    latency_log_sd: float = Field(0.4, ge=0.0)
    p_accept: float = Field(0.5, ge=0.0, le=1.0)
    p_accept_busy: float = Field(0.9, ge=0.0, le=1.0)
    p_ignore: float = Field(0.0, ge=0.0, le=1.0)


@dataclass
class _Plan:
    key: tuple[str | None, float]
    t_answer: float
    answer: str | None


class NegotiatingOperator:
    """``inner`` plus answers to the switcher's offers."""

    def __init__(self, inner: Operator, rng: np.random.Generator,
                 params: NegotiationParams | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        self.rng = rng
        self.params = params or NegotiationParams()
        self._plan: _Plan | None = None
        self.answers: list[tuple[float, str]] = []

    def _decide(self, state: TrialState, offer: str) -> _Plan:
        p = self.params
        neg = state.negotiation or {}
        started = state.t - (neg.get("deadline_s", 6.0) * max(neg.get("progress", 0.0), 0.0))
        key = (offer, round(started, 3))
        lat = float(p.latency_median_s * math.exp(p.latency_log_sd * self.rng.standard_normal()))
        if float(self.rng.random()) < p.p_ignore:
            return _Plan(key, math.inf, None)
        busy = (state.operator_state or {}).get("focus") == "task"
        pa = p.p_accept_busy if busy and offer == "autonomy" else p.p_accept
        answer = "accept" if float(self.rng.random()) < pa else "refuse"
        return _Plan(key, state.t + lat, answer)

    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        inp = self.inner.act(state, events)
        neg = state.negotiation
        if neg and neg.get("phase") == "active" and inp.loa is not None \
                and neg.get("human_offer") == inp.loa:
            # Pressed once already: a person waits for the answer instead of pressing the same
            # LOA again on every tick (the inner model keeps wanting that LOA meanwhile).
            inp = replace(inp, loa=None)
        if not neg or neg.get("phase") != "active" or neg.get("ai_offer") is None \
                or neg.get("human_offer") is not None:
            if neg is None or neg.get("phase") != "active":
                self._plan = None
            return inp
        if self._plan is None:
            self._plan = self._decide(state, str(neg["ai_offer"]))
        plan = self._plan
        if plan.answer is not None and state.t >= plan.t_answer - 1e-9:
            self.answers.append((state.t, plan.answer))
            answer, plan.answer = plan.answer, None
            return replace(inp, negotiation=answer)
        return inp


def with_negotiation(operator: Operator, switcher: str, seed: int,
                     params: NegotiationParams | None = None) -> Operator:
    """The hook every simulated-operator loop calls: wrap ``operator`` when ``switcher``
    negotiates (its own random stream from ``seed``), else return it unchanged."""
    from ocu_server.switching.switchers import REGISTRY

    spec = REGISTRY.get(switcher)
    if spec is None or not spec.negotiates:
        return operator
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x4E6]))
    return NegotiatingOperator(operator, rng, params)
