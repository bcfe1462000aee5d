"""NASA-TLX scoring and validation."""

from __future__ import annotations

import pytest

from ocu_server.tasks.tlx import TLX_PAIRS, TLX_SCALES, TlxError, parse_tlx, tlx_form

RATINGS = {"mental": 50, "physical": 10, "temporal": 30, "performance": 20, "effort": 40,
           "frustration": 5}


def _pairs(prefer_first: bool = True) -> list[dict[str, str]]:
    return [{"a": a, "b": b, "choice": a if prefer_first else b} for a, b in TLX_PAIRS]


def test_raw_and_weighted() -> None:
    s = parse_tlx({"ratings": RATINGS, "pairs": _pairs()}).score()
    assert s.raw == pytest.approx(155 / 6)
    # choosing the first of each (mental, physical, ...) pair: weights 5, 4, 3, 2, 1, 0
    assert s.weights == {"mental": 5, "physical": 4, "temporal": 3, "performance": 2,
                         "effort": 1, "frustration": 0}
    assert sum(s.weights.values()) == 15
    assert s.weighted == pytest.approx((5 * 50 + 4 * 10 + 3 * 30 + 2 * 20 + 1 * 40) / 15)
    assert parse_tlx({"ratings": RATINGS}).score().weighted is None


def test_form_has_standard_anchors() -> None:
    f = tlx_form()
    assert [s["name"] for s in f["scales"]] == list(TLX_SCALES)
    assert f["step"] == 5 and len(f["pairs"]) == 15
    assert TLX_SCALES["performance"]["low"] == "Perfect"
    assert TLX_SCALES["performance"]["high"] == "Failure"


@pytest.mark.parametrize("change, msg", [
    ({"mental": 105}, "outside 0..100"),
    ({"mental": -5}, "outside 0..100"),
    ({"mental": 33}, "multiple of 5"),
    ({"mental": 32.5}, "multiple of 5"),
    ({"mental": "high"}, "must be a number"),
    ({"mental": True}, "must be a number"),
    ({"boredom": 10}, "ratings.boredom"),
])
def test_bad_ratings(change: dict[str, object], msg: str) -> None:
    with pytest.raises(TlxError, match=msg):
        parse_tlx({"ratings": {**RATINGS, **change}})


def test_missing_rating() -> None:
    r = dict(RATINGS)
    del r["effort"]
    with pytest.raises(TlxError, match="missing rating"):
        parse_tlx({"ratings": r})


def test_inconsistent_pairs() -> None:
    with pytest.raises(TlxError, match="incomplete"):
        parse_tlx({"ratings": RATINGS, "pairs": _pairs()[:14]})
    dup = _pairs()
    dup[14] = dict(dup[0])
    with pytest.raises(TlxError, match="twice"):
        parse_tlx({"ratings": RATINGS, "pairs": dup})
    bad = _pairs()
    bad[0] = {"a": "mental", "b": "physical", "choice": "effort"}
    with pytest.raises(TlxError, match="not one of the pair"):
        parse_tlx({"ratings": RATINGS, "pairs": bad})
    same = _pairs()
    same[0] = {"a": "mental", "b": "mental", "choice": "mental"}
    with pytest.raises(TlxError, match="itself"):
        parse_tlx({"ratings": RATINGS, "pairs": same})
