"""How long a simulated person takes for a secondary-task item, and whether they get it right.

Mental rotation (Shepard & Metzler 1971, *Science* 171:701-703): the time to judge whether two
views show the same 3D figure grows linearly with the angle between the views, at a constant
mental rotation rate (~60 deg/s for their cube figures) on top of an intercept (~1 s: encoding,
comparison, response); errors were rare. Here a card's time is

    time = card_base_s + angle / rotation_rate_deg_s + card_response_s,  times a log-normal
           factor with coefficient of variation card_time_cv (per card)

where ``angle`` is read from the card's two view rotations (the card content the OCU shows).
A prompt without content uses ``default_angle_deg``. All parameters are in
:class:`~ocu_server.operators.params.Attention`; their sources are in ``docs/operators.md``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ocu_server.operators.params import Attention

__all__ = ["MIN_CARD_S", "card_angle_deg", "card_time_s", "judge"]

MIN_CARD_S = 0.8
"""Nobody judges a card faster (s): the intercept alone is ~1 s in Shepard & Metzler 1971."""


def card_angle_deg(card: dict[str, Any] | None) -> float | None:
    """The rotation angle (deg) between a card's two views, or None without view rotations."""
    if not isinstance(card, dict):
        return None
    try:
        ra = np.asarray(card["a"]["rotation"], dtype=np.float64)
        rb = np.asarray(card["b"]["rotation"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    if ra.shape != (3, 3) or rb.shape != (3, 3):
        return None
    c = (float(np.trace(rb @ ra.T)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def card_time_s(at: Attention, angle_deg: float | None, rng: np.random.Generator) -> float:
    """Undisturbed time (s) this person needs for one card shown at ``angle_deg`` (None: the
    default angle). Draws exactly one normal from ``rng``."""
    angle = at.default_angle_deg if angle_deg is None else angle_deg
    mean = at.card_base_s + angle / at.rotation_rate_deg_s + at.card_response_s
    cv = at.card_time_cv
    z = float(rng.standard_normal())
    if cv > 0.0:  # log-normal with the given mean and coefficient of variation
        s2 = math.log(1.0 + cv * cv)
        factor = math.exp(math.sqrt(s2) * z - 0.5 * s2)
    else:
        factor = 1.0
    return max(MIN_CARD_S, mean * factor)


def judge(at: Attention, truth: str, choices: tuple[str, ...], rng: np.random.Generator) -> str:
    """This person's answer to an item whose correct answer is ``truth``: wrong with
    probability ``error_rate``. Draws exactly one uniform from ``rng``."""
    wrong = float(rng.random()) < at.error_rate
    if not wrong:
        return truth
    return choices[1] if truth == choices[0] else choices[0]
