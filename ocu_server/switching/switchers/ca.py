"""``ca``: the cognitive-availability-aware MI switcher (ICHMS 2020; FOLLOWUPS.md section 2).

Rules (First activation, ``ca.fll``): (1) operator unavailable in teleoperation -> the robot
takes over; (2) unavailable in autonomy -> hold; (3) error small/medium -> hold; (4) error
*very* large and not reversing -> switch; (5) reversing with large error -> hold.
"""

from __future__ import annotations

from ocu_server.switching.switchers.rules import HERE, RuleSwitcher, RuleSwitcherConfig


class CaConfig(RuleSwitcherConfig):
    """The CA switcher (EMICS filter; ``fll_path`` None = the shipped ``ca.fll``)."""


class CaSwitcher(RuleSwitcher):
    kind = "ca"
    shipped_fll = HERE / "ca.fll"
    inputs = ("error", "speed", "current_loa", "cognitive_availability")
    explanations = (
        "operator unavailable (availability {cognitive_availability:.1f} deg) during "
        "teleoperation: the robot takes over",
        "operator unavailable (availability {cognitive_availability:.1f} deg): "
        "autonomy holds while the operator is away",
        "goal-directed motion error {error:.3f} m/s is small or medium: no change",
        "goal-directed motion error {error:.3f} m/s is large while not reversing",
        "goal-directed motion error {error:.3f} m/s is large but the operator is reversing: "
        "no change",
    )

    def __init__(self, config: CaConfig | None = None) -> None:
        super().__init__(config or CaConfig())
