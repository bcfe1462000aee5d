"""ocu_server.arena: arenas = a ROS map_server map + a ``scenario.yaml`` (see docs/architecture.md).

Public API: :class:`OccupancyMap`, :func:`load_map_yaml` / :func:`save_map_yaml`,
:class:`Scenario`, :class:`Arena`, :func:`load_arena`, :func:`list_arenas`, :func:`check_arena`,
:class:`ArenaError` (one-line ``file: field: reason``).
"""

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
