"""fuzzylite's tolerant float comparisons (``fl::Op::isLt`` & co.), re-implemented.

fuzzylite treats two scalars as equal when they are identical, both NaN, or closer than
``MACHEPS`` = 1e-6 (absolute). Every term vertex test and every defuzzifier comparison goes
through these, so an input within 1e-6 of a vertex counts as *on* the vertex.
"""

from __future__ import annotations

import math

#: fuzzylite's default ``fuzzylite::macheps`` (absolute tolerance).
MACHEPS = 1e-6


def is_eq(a: float, b: float, eps: float = MACHEPS) -> bool:
    """a == b within ``eps`` (NaN equals NaN)."""
    return a == b or abs(a - b) < eps or (math.isnan(a) and math.isnan(b))


def is_lt(a: float, b: float, eps: float = MACHEPS) -> bool:
    """a < b and not equal within ``eps``."""
    return not is_eq(a, b, eps) and a < b


def is_gt(a: float, b: float, eps: float = MACHEPS) -> bool:
    """a > b and not equal within ``eps``."""
    return not is_eq(a, b, eps) and a > b


def is_le(a: float, b: float, eps: float = MACHEPS) -> bool:
    """a <= b, or equal within ``eps``."""
    return is_eq(a, b, eps) or a < b


def is_ge(a: float, b: float, eps: float = MACHEPS) -> bool:
    """a >= b, or equal within ``eps``."""
    return is_eq(a, b, eps) or a > b


def fl_min(a: float, b: float) -> float:
    """``Op::min``: NaN-ignoring minimum."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return a if a < b else b


def fl_max(a: float, b: float) -> float:
    """``Op::max``: NaN-ignoring maximum."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return a if a > b else b
