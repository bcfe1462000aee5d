"""Switcher plugins behind one protocol (:class:`~.base.Switcher`), registered by name.

=========== ============================ ===================== ===================
name        class                        TrialConfig section   uses
=========== ============================ ===================== ===================
fuzzy       switching.emics.Emics        ``emics``             error, speed
threshold   switching.threshold...       ``threshold``         error
ca          switchers.ca.CaSwitcher      ``ca``                + LOA, availability
hier        switchers.hier.HierSwitcher  ``hier``              + intent (BOIR)
nemics      switchers.nemics.Nemics...   ``nemics``            EMICS + negotiation
none        (no switcher)
=========== ============================ ===================== ===================

A new switcher registers a :class:`SwitcherSpec` (name, config field of ``TrialConfig``, config
model, factory) with :func:`register`; the Trial builds it with :func:`build_switcher`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from ocu_server.switching.config import EmicsConfig, ThresholdConfig
from ocu_server.switching.emics import Emics
from ocu_server.switching.switchers.base import Switcher, SwitcherInput
from ocu_server.switching.switchers.ca import CaConfig, CaSwitcher
from ocu_server.switching.switchers.hier import HierConfig, HierSwitcher
from ocu_server.switching.switchers.nemics import Negotiation, NemicsConfig, NemicsSwitcher
from ocu_server.switching.threshold import ThresholdSwitcher


@dataclass(frozen=True)
class SwitcherSpec:
    """A registered switcher: ``config_field`` names its section in ``TrialConfig``;
    ``uses_availability`` / ``uses_intent``: whether it reads those inputs (the Trial then
    computes them); ``negotiates``: it takes operator LOA requests as offers."""

    name: str
    config_field: str
    config_type: type[BaseModel]
    factory: Callable[[Any], Switcher]
    description: str
    uses_availability: bool = False
    uses_intent: bool = False
    negotiates: bool = False


REGISTRY: dict[str, SwitcherSpec] = {}


def register(spec: SwitcherSpec) -> SwitcherSpec:
    """Add a switcher (the name must be new)."""
    if spec.name in REGISTRY or spec.name == "none":
        raise ValueError(f"switcher {spec.name!r} is already registered")
    REGISTRY[spec.name] = spec
    return spec


def switcher_spec(name: str) -> SwitcherSpec:
    """The spec of a registered switcher (``ValueError`` naming the choices)."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown switcher {name!r}; choose one of "
                         f"{', '.join([*REGISTRY, 'none'])}") from None


def build_switcher(name: str, config: BaseModel) -> Switcher:
    """Build switcher ``name`` from its config section."""
    spec = switcher_spec(name)
    if not isinstance(config, spec.config_type):
        raise TypeError(f"switcher {name!r} needs a {spec.config_type.__name__}")
    return spec.factory(config)


register(SwitcherSpec("fuzzy", "emics", EmicsConfig, Emics,
                      "EMICS: fuzzy (Mamdani) on the goal-directed motion error"))
register(SwitcherSpec("threshold", "threshold", ThresholdConfig, ThresholdSwitcher,
                      "switch when the filtered error exceeds a threshold"))
register(SwitcherSpec("ca", "ca", CaConfig, CaSwitcher,
                      "cognitive-availability-aware MI (operator state first)",
                      uses_availability=True))
register(SwitcherSpec("hier", "hier", HierConfig, HierSwitcher,
                      "HierEMICS: operator state, then intent, then error",
                      uses_availability=True, uses_intent=True))
register(SwitcherSpec("nemics", "nemics", NemicsConfig, NemicsSwitcher,
                      "NEMICS: EMICS offers, operator and AI negotiate", negotiates=True))

SWITCHER_NAMES: tuple[str, ...] = (*REGISTRY, "none")

__all__ = [
    "REGISTRY",
    "SWITCHER_NAMES",
    "CaConfig",
    "CaSwitcher",
    "HierConfig",
    "HierSwitcher",
    "Negotiation",
    "NemicsConfig",
    "NemicsSwitcher",
    "Switcher",
    "SwitcherInput",
    "SwitcherSpec",
    "build_switcher",
    "register",
    "switcher_spec",
]
