"""The ``./dev`` entry point's help and benchmark selection (without creating a venv)."""

from __future__ import annotations

import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def dev(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["sh", str(ROOT / "dev"), *args], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)


def test_help_lists_the_jobs_and_no_script_lines() -> None:
    r = dev("help")
    assert r.returncode == 0
    assert "./dev serve" in r.stdout and "./dev bench" in r.stdout
    assert "set -eu" not in r.stdout and "cd " not in r.stdout
    bad = dev("no-such-job")
    assert bad.returncode == 2 and "set -eu" not in bad.stdout


def test_bench_runs_benchmark_scripts_not_helpers() -> None:
    r = dev("bench", "--list")
    assert r.returncode == 0
    names = {Path(line).name for line in r.stdout.split()}
    assert "timing.py" not in names
    assert {"bench_arena.py", "bench_cli.py", "bench_trial.py"} <= names
