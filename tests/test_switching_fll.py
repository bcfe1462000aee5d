"""FLL parsing: the shipped file, edits without code changes, and errors naming the line."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ocu_server.switching import SHIPPED_FLL, FllError, FuzzyEngine
from ocu_server.switching.fuzzy_terms import Ramp, Rectangle, Trapezoid, Triangle

TEXT = SHIPPED_FLL.read_text()


def _line_of(text: str, needle: str) -> int:
    return next(i for i, ln in enumerate(text.splitlines(), 1) if needle in ln)


def test_shipped_fll_structure() -> None:
    eng = FuzzyEngine.from_fll(SHIPPED_FLL)
    spec = eng.spec
    assert spec.name == "emics"
    assert eng.input_names == ["error", "speed"]
    assert eng.output_names == ["change_LOA"]
    err = spec.inputs["error"]
    assert (err.minimum, err.maximum) == (0.0, 0.1)
    assert err.terms["medium"] == Trapezoid("medium", 1.0, 0.045, 0.055, 0.065, 0.080)
    assert spec.inputs["speed"].terms["zero"] == Triangle("zero", 1.0, -0.03, 0.0, 0.03)
    out = spec.outputs["change_LOA"]
    assert out.defuzzifier == "LargestOfMaximum" and out.resolution == 200
    assert math.isnan(out.default) and not out.lock_previous
    block = spec.rule_blocks[0]
    assert (block.conjunction, block.disjunction, block.implication) == (
        "Minimum", "Maximum", "Minimum")
    assert len(block.rules) == 3


def test_editing_the_file_changes_behaviour_without_code(tmp_path: Path) -> None:
    edited = TEXT.replace("defuzzifier: LargestOfMaximum 200", "defuzzifier: LargestOfMaximum 100")
    path = tmp_path / "e.fll"
    path.write_text(edited)
    assert FuzzyEngine.from_fll(path).evaluate(error=0.1, speed=0.2) == pytest.approx(0.99)
    no_rule3 = "\n".join(ln for ln in TEXT.splitlines() if "speed is reverse and" not in ln)
    eng = FuzzyEngine.from_fll_text(no_rule3.replace(" and speed is not reverse", ""))
    assert eng.evaluate(error=0.1, speed=-0.3) == pytest.approx(0.995)  # reversing now fires


def test_other_terms_parse() -> None:
    text = """Engine: t
InputVariable: x
  range: 0 1
  term: r Ramp 0.2 0.8
  term: q Rectangle 0.1 0.3 0.5
OutputVariable: y
  range: 0 1
  aggregation: Maximum
  defuzzifier: Centroid
  term: a Triangle 0 0.5 1
RuleBlock:
  conjunction: none
  disjunction: none
  implication: Minimum
  rule: if x is r then y is a with 0.5
"""
    eng = FuzzyEngine.from_fll_text(text)
    x = eng.spec.inputs["x"]
    assert x.terms["r"] == Ramp("r", 1.0, 0.2, 0.8)
    assert x.terms["q"] == Rectangle("q", 0.5, 0.1, 0.3)
    assert eng.spec.outputs["y"].resolution == 100
    assert eng.spec.rule_blocks[0].rules[0].weight == 0.5
    assert eng.evaluate(x=0.5) == pytest.approx(0.5, abs=1e-12)  # symmetric -> centroid 0.5


BAD = [
    ("term: small Trapezoid 0.000 0.000 0.035 0.060", "term: small Trapezoid 0 0 0.035",
     "needs 4 parameters"),
    ("term: zero Triangle -0.030 0.000 0.030", "term: zero Gaussian 0 0.01", "unsupported term"),
    ("range: -0.400 0.400", "range: -0.4", "range"),
    ("range: 0.000 0.100", "range: 0.000 abc", "expected a number"),
    ("lock-range: false\n  term: reverse", "lock-range: maybe\n  term: reverse", "true or false"),
    ("defuzzifier: LargestOfMaximum 200", "defuzzifier: Bisector 200", "defuzzifier"),
    ("defuzzifier: LargestOfMaximum 200", "defuzzifier: LargestOfMaximum -3", "resolution"),
    ("aggregation: Maximum", "aggregation: AlgebraicSum", "aggregation"),
    ("conjunction: Minimum", "conjunction: AlgebraicProduct", "conjunction"),
    ("activation: General", "activation: Highest 1", "activation"),
    ("enabled: true\n  range: 0.000", "colour: blue\n  range: 0.000", "unknown key"),
    ("then change_LOA is change", "then change_LOA is maybe", "unknown term"),
    ("if error is large and speed", "if error is huge and speed", "unknown term"),
    ("if error is large and speed", "if eror is large and speed", "unknown input variable"),
    ("if error is large and speed", "if error large and speed", "expected 'is'"),
    ("if error is large and speed", "if (error is large and speed", "missing ')'"),
    ("if error is large and speed", "when error is large and speed", "must start with 'if'"),
    ("speed is not reverse then", "speed is extremely reverse then", "unknown term"),
    ("then change_LOA is change", "then change_LOA is change with", "weight"),
    ("then change_LOA is change", "change_LOA is change", "no 'then'"),
]


@pytest.mark.parametrize(("old", "new", "reason"), BAD)
def test_fll_errors_name_the_line(old: str, new: str, reason: str) -> None:
    assert old in TEXT
    bad = TEXT.replace(old, new, 1)
    line = _line_of(bad, new.split("\n")[0])
    with pytest.raises(FllError) as info:
        FuzzyEngine.from_fll_text(bad)
    assert info.value.line == line
    assert str(info.value).startswith(f"line {line}: ")
    assert reason in info.value.reason


def test_structural_errors() -> None:
    with pytest.raises(FllError, match=r"line 1: key 'range' outside any section"):
        FuzzyEngine.from_fll_text("range: 0 1\n")
    with pytest.raises(FllError, match="no terms"):
        FuzzyEngine.from_fll_text("Engine: x\nInputVariable: a\n  range: 0 1\n")
    with pytest.raises(FllError, match=r"line 3: duplicate variable"):
        FuzzyEngine.from_fll_text("InputVariable: a\n  term: t Ramp 0 1\nInputVariable: a\n")
    with pytest.raises(FllError, match="line 2: expected 'key: value'"):
        FuzzyEngine.from_fll_text("Engine: x\nbogus line\n")
    no_defuzz = TEXT.replace("  defuzzifier: LargestOfMaximum 200\n", "")
    line = _line_of(no_defuzz, "OutputVariable:")
    with pytest.raises(FllError, match=f"line {line}: .*needs a defuzzifier"):
        FuzzyEngine.from_fll_text(no_defuzz)


def test_comments_and_blank_lines_are_ignored() -> None:
    text = "# header\n\n" + TEXT.replace("enabled: true", "enabled: true   # trailing")
    assert FuzzyEngine.from_fll_text(text).evaluate(error=0.1, speed=0.2) == pytest.approx(0.995)
