"""Arena layer costs: map loading, arena loading (with placement/reachability checks), full check.

Plain script: prints the median wall time per call (ms).
Run from the repository root: ``PYTHONPATH=. .venv/bin/python benchmarks/bench_arena.py``.
"""

from __future__ import annotations

from pathlib import Path

from timing import median_ms  # benchmarks/ is on sys.path when run as a script

from ocu_server.arena import check_arena, load_arena, load_map_yaml

REAL_MAP = Path("/work/shared/reference_maps/uob_cs_2017/map.yaml")


def main() -> None:
    for name in ("training", "sim_maze", "usar_office"):
        print(f"load_arena({name!r}):  {median_ms(lambda n=name: load_arena(n)):8.1f} ms")
        print(f"check_arena({name!r}): {median_ms(lambda n=name: check_arena(n)):8.1f} ms")
    if REAL_MAP.is_file():
        print(f"load_map_yaml(uob_cs_2017, 2208x1632): "
              f"{median_ms(lambda: load_map_yaml(REAL_MAP), 3):8.1f} ms")


if __name__ == "__main__":
    main()
