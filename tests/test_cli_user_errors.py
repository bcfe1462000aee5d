"""Issue 16's command-line findings: every user error is one line and exit 2, validated before
anything is written; read-only commands refuse a missing database; cheap start-up."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from ocu_server.cli import OPERATOR_KINDS, main

STUDY = """\
name: errstudy
arena: training
localisation: truth
training: null
conditions:
  - {name: HI, mode: hi, switcher: none}
  - {name: MI, mode: mi, switcher: fuzzy}
trial_time_limit_s: 30
"""


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    """``ocu-sim argv`` in-process: (exit status, stdout, stderr); argparse exits too."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = int(exc.code or 0) if not isinstance(exc.code, str) else 1
    out, err = capsys.readouterr()
    return rc, out, err


def one_line_error(rc: int, err: str, *needles: str) -> None:
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ocu-sim: error: "), err
    for n in needles:
        assert n in lines[0], lines[0]


@pytest.fixture
def study_file(tmp_path: Path) -> Path:
    f = tmp_path / "study.yaml"
    f.write_text(STUDY)
    return f


def test_operator_kinds_match_the_runner() -> None:
    from ocu_server.trial.runner import OPERATOR_KINDS as RUNNER_KINDS

    assert OPERATOR_KINDS == RUNNER_KINDS


def test_switcher_kinds_match_the_registry() -> None:
    from ocu_server.cli import SWITCHER_KINDS
    from ocu_server.switching.switchers import SWITCHER_NAMES

    assert tuple(SWITCHER_KINDS) == tuple(SWITCHER_NAMES)


@pytest.mark.parametrize("cmd", [["run", "--seed", "-1"], ["run", "--seed", "x"],
                                 ["batch", "--study", "s.yaml", "--participants", "1",
                                  "--seed", "-1"]])
def test_negative_seed_is_a_usage_error(cmd: list[str], capsys: pytest.CaptureFixture[str],
                                        tmp_path: Path) -> None:
    rc, _, err = run([*cmd, "--db", str(tmp_path / "x.sqlite3")] if cmd[0] == "batch" else cmd,
                     capsys)
    one_line_error(rc, err, "--seed", "invalid seed")
    assert not (tmp_path / "x.sqlite3").exists()


def test_run_refuses_an_infinite_time_limit(capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = run(["run", "--arena", "training", "--max-time", "inf"], capsys)
    one_line_error(rc, err, "--max-time")


def test_failed_batch_stores_nothing(study_file: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    db = tmp_path / "b.sqlite3"
    bad = tmp_path / "bad.yaml"
    bad.write_text(STUDY.replace("arena: training", "arena: sim_maz"))
    rc, _, err = run(["batch", "--study", str(bad), "--participants", "1", "--db", str(db)],
                     capsys)
    one_line_error(rc, err, "sim_maz", "unknown arena")
    rc, _, err = run(["batch", "--study", str(study_file), "--participants", "0",
                      "--db", str(db)], capsys)
    one_line_error(rc, err, "--participants")
    assert not db.exists()


def test_study_create_checks_arenas(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY.replace("  - {name: MI, mode: mi, switcher: fuzzy}",
                               "  - {name: MI, mode: mi, switcher: fuzzy, arena: sim_maz}"))
    db = tmp_path / "c.sqlite3"
    rc, _, err = run(["study", "create", str(f), "--db", str(db)], capsys)
    one_line_error(rc, err, "conditions[1].arena", "sim_maz")
    assert not db.exists()


def test_batch_continues_a_created_study_by_name(study_file: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "n.sqlite3")
    assert run(["study", "create", str(study_file), "--db", db], capsys)[0] == 0
    # the same file with another seed: a clear explanation, nothing run
    rc, _, err = run(["batch", "--study", str(study_file), "--participants", "1", "--seed", "1",
                      "--db", db, "--no-progress"], capsys)
    one_line_error(rc, err, "already exists", "its seed is 0, not 1", "--study errstudy")
    rc, _, err = run(["batch", "--study", "nosuch", "--participants", "1", "--db", db], capsys)
    one_line_error(rc, err, "no study of that name", "errstudy")
    # by name: the stored definition
    rc, out, err = run(["batch", "--study", "errstudy", "--participants", "1", "--db", db,
                        "--operator", "waypoints", "--no-progress"], capsys)
    assert rc == 0, err
    assert "study errstudy: 1 participant(s)" in out


def test_study_yaml_errors_read_like_arena_errors(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY.replace("{name: MI, mode: mi, switcher: fuzzy}",
                               "{name: MI, mode: mi, switcher: fuzzy, colour: red}"))
    rc, _, err = run(["study", "create", str(f), "--db", str(tmp_path / "d.sqlite3")], capsys)
    one_line_error(rc, err, f"{f}: conditions[1].colour: unknown field (not allowed here) "
                            "(line 7)")
    assert "Extra inputs" not in err
    f.write_text(STUDY.replace("trial_time_limit_s: 30", "trial_time_limit_s: [30"))
    rc, _, err = run(["study", "create", str(f), "--db", str(tmp_path / "d.sqlite3")], capsys)
    one_line_error(rc, err, f"{f}: line 9, column 1: malformed YAML")
    f.write_text(STUDY + "seed: -3\n")
    rc, _, err = run(["study", "create", str(f), "--db", str(tmp_path / "d.sqlite3")], capsys)
    one_line_error(rc, err, f"{f}: seed: Input should be greater than or equal to 0 (line 9)")


@pytest.mark.parametrize("cmd", [["metrics", "s"], ["study", "status"], ["study", "status", "s"],
                                 ["export", "s", "--out", "OUT"], ["analyze", "s"],
                                 ["fit", "s", "--grid", "alpha=0.05"],
                                 ["study", "register", "s", "P01"]])
def test_read_only_commands_refuse_a_missing_database(
        cmd: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "nonexistent-dir" / "x.sqlite3"
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in cmd]
    rc, _, err = run([*argv, "--db", str(missing)], capsys)
    one_line_error(rc, err, "no experiment database at", str(missing))
    assert not missing.parent.exists()


def test_export_to_an_existing_file_is_one_line(study_file: Path, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "e.sqlite3")
    assert run(["study", "create", str(study_file), "--db", db], capsys)[0] == 0
    target = tmp_path / "taken.csv"
    target.write_text("keep me")
    rc, _, err = run(["export", "errstudy", "--out", str(target), "--db", db], capsys)
    one_line_error(rc, err, "exists and is not a folder")
    assert target.read_text() == "keep me"


def test_fit_options(study_file: Path, tmp_path: Path,
                     capsys: pytest.CaptureFixture[str]) -> None:
    db = str(tmp_path / "f.sqlite3")
    assert run(["study", "create", str(study_file), "--db", db], capsys)[0] == 0
    rc, _, err = run(["fit", "errstudy", "--grid", "alpha=0.05", "--workers", "0", "--db", db],
                     capsys)
    one_line_error(rc, err, "--workers must be >= 1")
    rc, _, err = run(["fit", "errstudy", "--grid", "alpha=0.05:0.07:0.01,threshold=0.07",
                      "--db", db], capsys)
    one_line_error(rc, err, "no numeric parameter 'threshold'", "--switcher threshold")
    # window and penalty have defaults: the fit gets as far as the (empty) study
    rc, _, err = run(["fit", "errstudy", "--grid", "alpha=0.05", "--db", db], capsys)
    one_line_error(rc, err, "no completed HI trials")


def test_serve_bad_arena_and_busy_port(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = run(["serve", "--arena", "sim_maz"], capsys)
    one_line_error(rc, err, "sim_maz")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        rc, out, err = run(["serve", "--arena", "training", "--port", str(port)], capsys)
    one_line_error(rc, err, f"cannot listen on 127.0.0.1:{port}", "already in use")
    assert "serving" not in out


@pytest.mark.parametrize("argv", [["--version"], ["arenas", "--json"]])
def test_cheap_commands_import_no_heavy_modules(argv: list[str]) -> None:
    code = ("import sys, json\nfrom ocu_server.cli import main\n"
            "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'fastapi', 'uvicorn', 'pydantic', "
            "'matplotlib', 'ocu_server.api', 'ocu_server.trial') if m in sys.modules)\n"
            "print(json.dumps(heavy), file=sys.stderr)\n")
    r = subprocess.run([sys.executable, "-c", code, *argv], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stderr.strip().splitlines()[-1]) == []
    if argv[0] == "arenas":
        assert {a["name"] for a in json.loads(r.stdout)} >= {"sim_maze", "training"}
    else:
        assert r.stdout.startswith("ocu-sim ")


def test_serve_help_still_lists_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, _ = run(["serve", "--help"], capsys)
    assert rc == 0 and "--camera-port" in out and "--time-scale" in out
