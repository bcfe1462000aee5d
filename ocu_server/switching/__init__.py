"""ocu_server.switching: EMICS (fuzzy switcher), threshold switcher, LOA multiplexer, modes.

See ``/work/shared/reference/EMICS.md`` (the spec) and ``emics.fll`` (the rule base).
"""

from ocu_server.switching.config import EmicsConfig, ThresholdConfig
from ocu_server.switching.decision import SwitchDecision
from ocu_server.switching.emics import Emics
from ocu_server.switching.fll import FllError
from ocu_server.switching.fuzzy import SHIPPED_FLL, FuzzyEngine, FuzzyEvaluation, default_engine
from ocu_server.switching.loa import Loa, LoaChange, LoaMux, Refusal
from ocu_server.switching.modes import POLICIES, ControlMode, Initiator, ModePolicy, policy_for
from ocu_server.switching.threshold import ThresholdSwitcher

__all__ = [
    "POLICIES",
    "SHIPPED_FLL",
    "ControlMode",
    "Emics",
    "EmicsConfig",
    "FllError",
    "FuzzyEngine",
    "FuzzyEvaluation",
    "Initiator",
    "Loa",
    "LoaChange",
    "LoaMux",
    "ModePolicy",
    "Refusal",
    "SwitchDecision",
    "ThresholdConfig",
    "ThresholdSwitcher",
    "default_engine",
    "policy_for",
]
