"""The study/metrics/export CLI functions (wired into ``ocu-sim`` by the lead)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from ocu_server.experiment.cli import StudyCliError, add_study_commands

STUDY = """
name: clistudy
arena: training
localisation: truth
training: null
conditions:
  - {name: HI, mode: hi, switcher: none}
trial_time_limit_s: 60
"""


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="ocu-sim")
    add_study_commands(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return int(args.func(args))


def test_cli_flow(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "cli.sqlite3")
    f = tmp_path / "study.yaml"
    f.write_text(STUDY)
    assert _run(["study", "create", str(f), "--db", db]) == 0
    assert "created study 'clistudy'" in capsys.readouterr().out
    assert _run(["study", "register", "clistudy", "P01", "--db", db]) == 0
    assert _run(["study", "status", "--db", db]) == 0
    assert "clistudy: 1 conditions" in capsys.readouterr().out
    assert _run(["study", "run", "clistudy", "--participants", "1", "--prefix", "P",
                 "--db", db]) == 0
    assert _run(["study", "status", "clistudy", "--db", db]) == 0
    out = capsys.readouterr().out
    assert "P01 (#0): HI[completed]; next: -" in out
    assert _run(["metrics", "clistudy", "--db", db]) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:3] == ["participant", "condition", "status"]
    assert table[1].split()[:3] == ["P01", "HI", "completed"]
    assert _run(["export", "clistudy", "--format", "csv", "--out", str(tmp_path / "x"),
                 "--db", db]) == 0
    assert (tmp_path / "x" / "clistudy_metrics.csv").is_file()
    try:
        import mcap  # noqa: F401
    except ImportError:
        return
    assert _run(["export", "clistudy", "--out", str(tmp_path / "y"), "--mcap", "--db", db]) == 0
    assert len(list((tmp_path / "y" / "mcap").glob("*.mcap"))) == 1
    assert _run(["export", "clistudy", "--out", str(tmp_path / "z"), "--mcap", "--trial", "999",
                 "--no-scans", "--db", db]) == 0
    assert not list((tmp_path / "z" / "mcap").glob("*.mcap"))  # no trial 999: no MCAP


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    db = str(tmp_path / "cli.sqlite3")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nconditions: []\n")
    cases = [["study", "create", str(bad), "--db", db],
             ["study", "create", str(tmp_path / "none.yaml"), "--db", db],
             ["metrics", "nostudy", "--db", db],
             ["study", "status", "nostudy", "--db", db],
             ["study", "register", "nostudy", "P1", "--db", db]]
    for argv in cases:
        with pytest.raises(StudyCliError) as ei:
            _run(argv)
        assert str(ei.value) and "\n" not in str(ei.value)
