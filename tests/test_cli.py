"""The ``ocu-sim`` command line, run as a real subprocess."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest


def ocu(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ocu_server", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_arenas_lists_the_shipped_arenas() -> None:
    r = ocu("arenas", "--json")
    assert r.returncode == 0, r.stderr
    names = {a["name"] for a in json.loads(r.stdout)}
    assert {"sim_maze", "usar_office", "training"} <= names


def test_arena_check_ok_by_name_and_by_path() -> None:
    r = ocu("arena", "check", "training")
    assert r.returncode == 0, r.stderr
    assert "OK" in r.stdout
    folder = Path(__file__).parents[1] / "arenas" / "training" / "scenario.yaml"
    r = ocu("arena", "check", str(folder))
    assert r.returncode == 0, r.stderr


@pytest.mark.parametrize(("scenario", "needle"), [
    ("name: x\nmap: map.yaml\nstart: {x: 0, y: [\n", "malformed YAML"),
    ("name: x\nmap: missing.yaml\nstart: {x: 0, y: 0, theta: 0}\nwaypoints: {}\nroute: []\n",
     "missing.yaml"),
])
def test_bad_arena_is_one_line_and_exit_2(tmp_path: Path, scenario: str, needle: str) -> None:
    (tmp_path / "scenario.yaml").write_text(scenario)
    r = ocu("arena", "check", str(tmp_path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr


def test_unknown_arena_and_bad_options_exit_2() -> None:
    r = ocu("run", "--arena", "no_such_arena")
    assert r.returncode == 2 and "unknown arena" in r.stderr and "sim_maze" in r.stderr
    r = ocu("run", "--max-time", "-5")
    assert r.returncode == 2 and "--max-time" in r.stderr
    r = ocu("run", "--mode", "bogus")
    assert r.returncode == 2 and "invalid choice" in r.stderr


def test_run_json_is_deterministic_for_a_seed() -> None:
    args = ("run", "--arena", "training", "--mode", "autonomy", "--operator", "waypoints",
            "--seed", "4", "--max-time", "30", "--json", "--quiet")
    a, b = ocu(*args), ocu(*args)
    assert a.returncode == 0, a.stderr
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    for key in ("completed", "sim_time_s", "wall_time_s", "collisions", "path_length_m",
                "leg_times_s", "localisation_error_m", "seed", "loa_switches", "time_in_loa_s"):
        assert key in ja
    ja.pop("wall_time_s"), jb.pop("wall_time_s")
    ja.pop("real_time_factor"), jb.pop("real_time_factor")
    assert ja == jb
    assert ja["seed"] == 4 and ja["path_length_m"] > 1.0
