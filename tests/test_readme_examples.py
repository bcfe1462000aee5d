"""README.md's command-line examples are tests: the ``sh`` walkthrough runs command by command in
an empty folder (each must exit 0), every ``ocu-sim`` option the synopsis names must exist, and
every inline ``ocu-sim ...`` example in the prose must parse. A README example that breaks
fails here."""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from ocu_server.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def fenced(lang: str) -> list[str]:
    """The bodies of the README's ```lang blocks."""
    return re.findall(rf"^```{lang}\n(.*?)^```", README, flags=re.S | re.M)


def walkthrough() -> list[str]:
    """The ``ocu-sim`` lines of the README's sh blocks, in order."""
    return [line.strip() for block in fenced("sh") for line in block.splitlines()
            if line.strip().startswith("ocu-sim ")]


def synopsis() -> list[list[str]]:
    """The synopsis (```text) as one word list per ``ocu-sim`` command (continuations joined)."""
    out: list[list[str]] = []
    for block in fenced("text"):
        for line in block.splitlines():
            words = line.split("#", 1)[0].split()
            if not words:
                continue
            if words[0] == "ocu-sim":
                out.append(words[1:])
            elif out:
                out[-1].extend(words)
    return out


def test_the_readme_has_examples() -> None:
    assert len(walkthrough()) >= 8 and len(synopsis()) >= 10
    assert any(c.startswith("ocu-sim fit ") for c in walkthrough())


def test_readme_mentions_what_a_newcomer_needs() -> None:
    for needle in ("`human`", "`--switcher none`", "study run", "--no-baseline", "--no-progress",
                   "`waypoints`, `idle`) never move the robot", "--window", "--penalty",
                   "expert rotating in place: error 0", "`batch --study NAME`"):
        assert needle in README, needle


def test_run_summary_says_the_expert_rotates_in_place() -> None:
    r = subprocess.run([sys.executable, "-m", "ocu_server", "run", "--arena", "training",
                        "--mode", "mi", "--operator", "idle", "--max-time", "10", "--quiet",
                        "--localisation", "truth"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "expert rotating in place: error 0" in r.stdout


def _subparser(words: list[str]) -> tuple[str, object]:
    import argparse

    parser = build_parser([words[0]])
    name = words[0]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    p = sub.choices[name]
    if name in ("study", "arena"):  # two-level commands
        inner = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        for w in words[1:]:
            if w in inner.choices:
                return f"{name} {w}", inner.choices[w]
    return name, p


def test_every_synopsis_option_exists() -> None:
    for words in synopsis():
        for part in " ".join(words).split(" | "):  # "create FILE | register STUDY CODE | ..."
            ws = part.split()
            if words[0] in ("study",) and ws[0] != "study":
                ws = ["study", *ws]
            name, p = _subparser(ws)
            options = {s for a in p._actions for s in a.option_strings}  # type: ignore[attr-defined]
            for w in ws:
                opt = w.strip("[]").split("=")[0]
                if opt.startswith("--"):
                    assert opt in options, f"README synopsis: '{name}' has no option {opt}"


def test_inline_examples_parse() -> None:
    inline = re.findall(r"`(ocu-sim [^`]+)`", README)
    assert inline
    for cmd in inline:
        words = shlex.split(cmd)[1:]
        if any(w.isupper() or "|" in w or "..." in w for w in words):  # a placeholder form
            continue
        build_parser(words).parse_args(words)


@pytest.mark.slow
def test_walkthrough_runs(tmp_path: Path) -> None:
    # The README's paths are relative to a checkout; the commands run in an empty folder, so
    # the example files are named by their absolute path (a copy named ``ocu_server/...`` in
    # the folder would shadow the installed package for ``python -m ocu_server``).
    examples = ROOT / "ocu_server" / "experiment" / "examples"
    outputs: dict[str, str] = {}
    for cmd in walkthrough():
        argv = [str(examples / a.removeprefix("ocu_server/experiment/examples/"))
                if a.startswith("ocu_server/experiment/examples/") else a
                for a in shlex.split(cmd)[1:]]
        r = subprocess.run([sys.executable, "-m", "ocu_server", *argv], cwd=tmp_path,
                           capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"README example failed: {cmd}\n{r.stderr[-2000:]}"
        outputs[argv[0]] = r.stdout
    summary = json.loads(outputs["run"])
    assert {"completed", "sim_time_s", "loa_switches", "time_in_loa_s", "seed"} <= set(summary)
    assert (tmp_path / "analysis_quickstart" / "report.html").is_file()
    assert (tmp_path / "fit_quickstart" / "fit_heatmap.png").is_file()
    fit = json.loads((tmp_path / "fit_quickstart" / "fit.json").read_text())
    assert set(fit["best"]) == {"alpha", "threshold"} and fit["trials"] >= 1
    assert any((tmp_path / "export_quickstart").glob("quickstart_*.csv"))
