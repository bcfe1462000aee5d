"""Finding arenas on the search path (``$OCU_SIM_ARENAS`` then the shipped ``arenas/``).

Kept apart from :mod:`ocu_server.arena.loader` so that listing arenas (``ocu-sim arenas``) reads
only the scenario files' descriptions and imports neither numpy nor pydantic.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ocu_server.arena.errors import ArenaError
from ocu_server.arena.yamlio import load_yaml_mapping

__all__ = ["ENV_VAR", "SCENARIO_FILE", "ArenaInfo", "arena_search_dirs", "list_arenas",
           "shipped_arenas_dir"]

SCENARIO_FILE = "scenario.yaml"
ENV_VAR = "OCU_SIM_ARENAS"


@dataclass(frozen=True)
class ArenaInfo:
    """A shipped or user arena found on the search path."""

    name: str
    path: Path
    description: str = ""


# -- locating ------------------------------------------------------------------------------
def shipped_arenas_dir() -> Path:
    """The ``arenas/`` folder shipped next to the ``ocu_server`` package."""
    return Path(__file__).resolve().parents[2] / "arenas"


def arena_search_dirs() -> list[Path]:
    """``$OCU_SIM_ARENAS`` folders (os.pathsep-separated; first wins) then the shipped one."""
    extra = [Path(p).expanduser() for p in os.environ.get(ENV_VAR, "").split(os.pathsep) if p]
    return [*extra, shipped_arenas_dir()]


def list_arenas() -> list[ArenaInfo]:
    """Arenas found on the search path, by name (an earlier folder shadows a later one)."""
    found: dict[str, ArenaInfo] = {}
    for d in arena_search_dirs():
        if not d.is_dir():
            continue
        for sub in sorted(d.iterdir()):
            scn = sub / SCENARIO_FILE
            if sub.name in found or not scn.is_file():
                continue
            description = ""
            try:
                doc, _ = load_yaml_mapping(scn)
                description = str(doc.get("description", "") or "")
            except ArenaError:
                description = "(unreadable scenario.yaml)"
            found[sub.name] = ArenaInfo(sub.name, sub, " ".join(description.split()))
    return sorted(found.values(), key=lambda a: a.name)
