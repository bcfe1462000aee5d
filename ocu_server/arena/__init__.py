"""ocu_server.arena: arenas = a ROS map_server map + a ``scenario.yaml`` (see docs/architecture.md).

Public API: :class:`OccupancyMap`, :func:`load_map_yaml` / :func:`save_map_yaml`,
:class:`Scenario`, :class:`Arena`, :func:`load_arena`, :func:`list_arenas`, :func:`check_arena`,
:class:`ArenaError` (one-line ``file: field: reason``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ocu_server.arena.errors import ArenaError
    from ocu_server.arena.loader import (
        Arena,
        ArenaInfo,
        ArenaReport,
        build_world,
        check_arena,
        list_arenas,
        load_arena,
        route_leg_paths,
    )
    from ocu_server.arena.mapfile import load_map_yaml, save_map_yaml
    from ocu_server.arena.occupancy import FREE, OCCUPIED, UNKNOWN, OccupancyMap
    from ocu_server.arena.scenario import (
        Hazard,
        LaserNoiseRegion,
        Obstacle,
        PoseSpec,
        Region,
        Scenario,
        SecondaryTaskRegion,
        Victim,
        WeakCommsRegion,
    )

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "Arena",
    "ArenaError",
    "ArenaInfo",
    "ArenaReport",
    "Hazard",
    "LaserNoiseRegion",
    "Obstacle",
    "OccupancyMap",
    "PoseSpec",
    "Region",
    "Scenario",
    "SecondaryTaskRegion",
    "Victim",
    "WeakCommsRegion",
    "build_world",
    "check_arena",
    "list_arenas",
    "load_arena",
    "load_map_yaml",
    "route_leg_paths",
    "save_map_yaml",
]

# Lazy re-exports (PEP 562): ``ocu-sim arenas`` imports ``ocu_server.arena.search`` without
# paying for numpy, scipy and pydantic; ``from ocu_server.arena import X`` still works.
_EXPORTS = {
    "ArenaError": "ocu_server.arena.errors",
    "Arena": "ocu_server.arena.loader",
    "ArenaInfo": "ocu_server.arena.search",
    "ArenaReport": "ocu_server.arena.loader",
    "build_world": "ocu_server.arena.loader",
    "check_arena": "ocu_server.arena.loader",
    "list_arenas": "ocu_server.arena.search",
    "load_arena": "ocu_server.arena.loader",
    "route_leg_paths": "ocu_server.arena.loader",
    "load_map_yaml": "ocu_server.arena.mapfile",
    "save_map_yaml": "ocu_server.arena.mapfile",
    "FREE": "ocu_server.arena.occupancy",
    "OCCUPIED": "ocu_server.arena.occupancy",
    "UNKNOWN": "ocu_server.arena.occupancy",
    "OccupancyMap": "ocu_server.arena.occupancy",
    "Hazard": "ocu_server.arena.scenario",
    "LaserNoiseRegion": "ocu_server.arena.scenario",
    "Obstacle": "ocu_server.arena.scenario",
    "PoseSpec": "ocu_server.arena.scenario",
    "Region": "ocu_server.arena.scenario",
    "Scenario": "ocu_server.arena.scenario",
    "SecondaryTaskRegion": "ocu_server.arena.scenario",
    "Victim": "ocu_server.arena.scenario",
    "WeakCommsRegion": "ocu_server.arena.scenario",
}


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
