"""fuzzylite ``First`` activation and hedges, against the C++ fuzzylite oracle
(``tests/data/fuzzy_golden_switchers.json``, ``scripts/gen_fuzzy_golden.py --switchers``)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import pytest

from ocu_server.switching.fll import FllError
from ocu_server.switching.fuzzy import FuzzyEngine

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((Path(__file__).parent / "data" / "fuzzy_golden_switchers.json").read_text())


@pytest.mark.parametrize("name", ["ca", "hier", "hedges"])
def test_engine_matches_cpp_fuzzylite(name: str) -> None:
    entry = GOLDEN["engines"][name]
    fll = entry["fll"]
    text = fll if name == "hedges" else (ROOT / fll).read_text()
    assert hashlib.sha256(text.encode()).hexdigest() == entry["fll_sha256"], \
        "rule base changed: regenerate with scripts/gen_fuzzy_golden.py --switchers"
    eng = FuzzyEngine.from_fll_text(text)
    names = entry["inputs"]
    bad = []
    for row in entry["rows"]:
        out = eng.evaluate(**dict(zip(names, row[:-1], strict=True)))
        ref = row[-1]
        ok = math.isnan(out) if ref is None else abs(out - ref) <= 1e-12
        if not ok:
            bad.append((row, out))
    assert not bad, f"{len(bad)} of {len(entry['rows'])} rows differ, e.g. {bad[:3]}"


def test_first_triggers_only_first_nonzero_rule() -> None:
    eng = FuzzyEngine.from_fll(ROOT / "ocu_server/switching/switchers/hier.fll")
    ev = eng.evaluate_detailed(error=0.09, speed=0.2, current_loa=1, cognitive_availability=10,
                               boir=0.55)
    assert ev.triggered == [False, False, False, True, False, False, False]
    assert ev.rule_activations[5][1] > 0  # rule 6 had a degree too, but First ignored it
    assert ev.output == pytest.approx(-0.505)


def test_very_hedge_squares_and_not_very() -> None:
    text = GOLDEN["engines"]["hedges"]["fll"]
    eng = FuzzyEngine.from_fll_text(text)
    rule_not_very = eng.spec.rule_blocks[0].rules[1].antecedent
    assert rule_not_very.hedges == ("not", "very")  # type: ignore[union-attr]
    ev = eng.evaluate_detailed(a=0.35, b=0.5)
    low = 0.35 / 0.7  # Ramp 0.7 -> 0: mu(0.35) = 0.5
    assert ev.rule_activations[1][1] == pytest.approx(1 - low * low)


@pytest.mark.parametrize(("value", "msg"), [
    ("First 0", "positive integer"), ("First x", "positive integer"),
    ("First 1 nan", "finite"), ("First 1 0 2", "expected"), ("Highest 1", "unsupported"),
    ("General 2", "no parameters")])
def test_activation_errors(value: str, msg: str) -> None:
    text = GOLDEN["engines"]["hedges"]["fll"].replace("activation: First 2 0.3",
                                                      f"activation: {value}")
    with pytest.raises(FllError, match=msg):
        FuzzyEngine.from_fll_text(text)


def test_unknown_hedge_is_an_error() -> None:
    text = GOLDEN["engines"]["hedges"]["fll"].replace("a is very high", "a is extremely high")
    with pytest.raises(FllError, match="supported hedges"):
        FuzzyEngine.from_fll_text(text)
