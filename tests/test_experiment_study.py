"""Study definitions and counterbalancing (Williams designs, permutations)."""

from __future__ import annotations

import itertools
from collections import Counter
from pathlib import Path

import pytest

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.study import (
    assign_order,
    check_participant_code,
    load_study,
    order_table,
    parse_study,
    williams_rows,
)

STUDY_YAML = """
name: exp1
arena: sim_maze
design: latin_square
conditions:
  - {name: HI, mode: hi, switcher: none}
  - {name: MI, mode: mi}
  - {name: RI, mode: ri}
training: {arena: training, time_limit_s: 240, max_collisions: 0}
baseline: {task: mental_rotation}
trial_time_limit_s: 900
"""


@pytest.mark.parametrize("k", [2, 3, 4, 5, 6])
def test_williams_is_balanced(k: int) -> None:
    rows = williams_rows(k)
    assert len(rows) == (k if k % 2 == 0 else 2 * k)
    for row in rows:
        assert sorted(row) == list(range(k))
    for pos in range(k):  # each condition equally often in each position
        counts = Counter(row[pos] for row in rows)
        assert set(counts) == set(range(k)) and len(set(counts.values())) == 1
    # every ordered pair of distinct conditions is adjacent equally often (first-order carry-over)
    adj = Counter((r[i], r[i + 1]) for r in rows for i in range(k - 1))
    pairs = list(itertools.permutations(range(k), 2))
    assert set(adj) == set(pairs)
    assert len(set(adj.values())) == 1


def test_assign_order_deterministic_and_cycles() -> None:
    assert assign_order("latin_square", 0, 3) == [0, 1, 2]
    assert assign_order("latin_square", 7, 3) == assign_order("latin_square", 1, 3)
    perms = order_table("all_permutations", 3)
    assert len(perms) == 6
    assert [assign_order("all_permutations", i, 3) for i in range(6)] == [list(p) for p in perms]
    with pytest.raises(ValueError):
        assign_order("latin_square", -1, 3)


def test_load_study_yaml(tmp_path: Path) -> None:
    f = tmp_path / "s.yaml"
    f.write_text(STUDY_YAML)
    d = load_study(f)
    assert [c.name for c in d.conditions] == ["HI", "MI", "RI"]
    assert d.training is not None and d.training.time_limit_s == 240
    assert d.order_for(1) == ["MI", "RI", "HI"]
    cfg = d.trial_config(d.condition("MI"))
    assert cfg.mode.value == "mi" and cfg.max_time_s == 900


@pytest.mark.parametrize("doc, where", [
    ({"name": "x", "conditions": []}, "conditions"),
    ({"name": "x", "conditions": [{"name": "A", "mode": "warp"}]}, "conditions[0].mode"),
    ({"name": "x", "conditions": [{"name": "A", "mode": "hi"}, {"name": "A", "mode": "mi"}]},
     "duplicate"),
    ({"name": "x", "conditions": [{"name": "A", "mode": "hi"}], "design": "random"}, "design"),
    ({"name": "x", "conditions": [{"name": "A", "mode": "hi"}], "colour": 1}, "colour"),
])
def test_bad_study_is_one_line(doc: dict[str, object], where: str) -> None:
    with pytest.raises(StudyError) as ei:
        parse_study(doc)
    assert ei.value.code == "bad_study"
    assert where in str(ei.value) and "\n" not in str(ei.value)


def test_bad_yaml_file(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("name: [unclosed")
    with pytest.raises(StudyError, match=r"bad.yaml: line 1, column 16: malformed YAML"):
        load_study(f)
    with pytest.raises(StudyError, match="cannot read"):
        load_study(tmp_path / "missing.yaml")


@pytest.mark.parametrize("code", ["P01", "a-b_c", "X" * 32])
def test_participant_code_ok(code: str) -> None:
    assert check_participant_code(code) == code


@pytest.mark.parametrize("code", ["", "John Smith", "X" * 33, "émilie", "p/1"])
def test_participant_code_rejected(code: str) -> None:
    with pytest.raises(StudyError) as ei:
        check_participant_code(code)
    assert ei.value.code == "bad_participant_code"


@pytest.mark.parametrize("name", ["experiment1.yaml", "experiment2.yaml"])
def test_example_studies_load(name: str) -> None:
    path = Path(__file__).resolve().parents[1] / "ocu_server" / "experiment" / "examples" / name
    d = load_study(path)
    assert len(d.conditions) == 3 and d.training is not None
    assert len({tuple(d.order_for(i)) for i in range(6)}) == 6  # all 6 orders used


def test_example_switchers_study_loads() -> None:
    path = (Path(__file__).resolve().parents[1] / "ocu_server" / "experiment" / "examples"
            / "experiment_switchers.yaml")
    d = load_study(path)
    assert [c.switcher for c in d.conditions] == ["none", "fuzzy", "hier", "nemics"]
    assert d.arena == "sim_maze" and d.training is not None
    assert len({tuple(d.order_for(i)) for i in range(4)}) == 4  # a 4 x 4 latin square
