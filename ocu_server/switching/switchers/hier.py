"""``hier``: HierEMICS (ICHMS 2022; FOLLOWUPS.md section 3): operator state, then intent, then
EMICS's error rules, in a First-activation criticality hierarchy (``hier.fll``).

Goal gating is EMICS's (frozen without an active expert goal). ``gate_on_goal: false``
reproduces the original code's assignment bug (``if (mi_active_ = 1)``: always on).
"""

from __future__ import annotations

from ocu_server.switching.switchers.rules import HERE, RuleSwitcher, RuleSwitcherConfig


class HierConfig(RuleSwitcherConfig):
    """The HierEMICS switcher (EMICS filter; ``fll_path`` None = the shipped ``hier.fll``)."""


class HierSwitcher(RuleSwitcher):
    kind = "hier"
    shipped_fll = HERE / "hier.fll"
    inputs = ("error", "speed", "current_loa", "cognitive_availability", "boir")
    explanations = (
        "operator unavailable (availability {cognitive_availability:.1f} deg): autonomy holds",
        "operator unavailable (availability {cognitive_availability:.1f} deg) while the robot "
        "moves under teleoperation: the robot takes over",
        "operator unavailable (availability {cognitive_availability:.1f} deg) and no recognised "
        "goal (intent {boir:.2f}): the robot takes over",
        "the operator pursues a recognised goal of their own (intent {boir:.2f}): no change",
        "goal-directed motion error {error:.3f} m/s is small or medium: no change",
        "goal-directed motion error {error:.3f} m/s is large while not reversing",
        "goal-directed motion error {error:.3f} m/s is large but the operator is reversing: "
        "no change",
    )

    def __init__(self, config: HierConfig | None = None) -> None:
        super().__init__(config or HierConfig())
