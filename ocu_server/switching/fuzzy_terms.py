"""Membership-function terms of the FLL subset: Triangle, Trapezoid, Ramp, Rectangle.

Each ``membership`` follows fuzzylite 6 semantics exactly: vertex tests use the tolerant
comparisons of :mod:`ocu_server.switching.tolerance` (1e-6), and the arithmetic is done in the
same order as fuzzylite so the results are bit-identical. Written by hand (scalar branches)
because the tolerant vertex logic is what matters; vectorising it would obscure it, and terms
are evaluated only a few times per engine call (output grids are precomputed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocu_server.switching.tolerance import is_eq, is_ge, is_gt, is_le, is_lt


@dataclass(frozen=True, slots=True)
class Term:
    """Base of all terms: a name and a height (peak membership, default 1)."""

    name: str
    height: float

    def membership(self, x: float) -> float:  # pragma: no cover - abstract
        raise NotImplementedError

    @property
    def kind(self) -> str:
        return type(self).__name__


@dataclass(frozen=True, slots=True)
class Triangle(Term):
    """Triangle with vertices a <= b <= c."""

    a: float
    b: float
    c: float

    def membership(self, x: float) -> float:
        if math.isnan(x):
            return math.nan
        if is_lt(x, self.a) or is_gt(x, self.c):
            return self.height * 0.0
        if is_eq(x, self.b):
            return self.height * 1.0
        if is_lt(x, self.b):
            if self.a == -math.inf:
                return self.height * 1.0
            return self.height * (x - self.a) / (self.b - self.a)
        if self.c == math.inf:
            return self.height * 1.0
        return self.height * (self.c - x) / (self.c - self.b)


@dataclass(frozen=True, slots=True)
class Trapezoid(Term):
    """Trapezoid with vertices a <= b <= c <= d (plateau [b, c])."""

    a: float
    b: float
    c: float
    d: float

    def membership(self, x: float) -> float:
        if math.isnan(x):
            return math.nan
        if is_lt(x, self.a) or is_gt(x, self.d):
            return self.height * 0.0
        if is_lt(x, self.b):
            if self.a == -math.inf:
                return self.height * 1.0
            return self.height * min(1.0, (x - self.a) / (self.b - self.a))
        if is_le(x, self.c):
            return self.height * 1.0
        if is_lt(x, self.d):
            if self.d == math.inf:
                return self.height * 1.0
            return self.height * (self.d - x) / (self.d - self.c)
        if self.d == math.inf:
            return self.height * 1.0
        return self.height * 0.0


@dataclass(frozen=True, slots=True)
class Ramp(Term):
    """Ramp from ``start`` (membership 0) to ``end`` (membership 1); either direction."""

    start: float
    end: float

    def membership(self, x: float) -> float:
        if math.isnan(x):
            return math.nan
        if is_eq(self.start, self.end):
            return self.height * 0.0
        if is_lt(self.start, self.end):
            if is_le(x, self.start):
                return self.height * 0.0
            if is_ge(x, self.end):
                return self.height * 1.0
            return self.height * (x - self.start) / (self.end - self.start)
        if is_ge(x, self.start):
            return self.height * 0.0
        if is_le(x, self.end):
            return self.height * 1.0
        return self.height * (self.start - x) / (self.start - self.end)


@dataclass(frozen=True, slots=True)
class Rectangle(Term):
    """Membership ``height`` on [start, end] (tolerant bounds), 0 elsewhere."""

    start: float
    end: float

    def membership(self, x: float) -> float:
        if math.isnan(x):
            return math.nan
        if is_ge(x, self.start) and is_le(x, self.end):
            return self.height * 1.0
        return self.height * 0.0


#: term class name in FLL -> (constructor, number of vertex parameters)
TERM_KINDS: dict[str, tuple[type[Term], int]] = {
    "Triangle": (Triangle, 3),
    "Trapezoid": (Trapezoid, 4),
    "Ramp": (Ramp, 2),
    "Rectangle": (Rectangle, 2),
}


def make_term(kind: str, name: str, params: list[float]) -> Term:
    """Build a term from its FLL class name and parameters (vertices, optional height).

    Raises ``ValueError`` for an unknown class or a wrong parameter count.
    """
    if kind not in TERM_KINDS:
        raise ValueError(f"unsupported term class {kind!r} (supported: {', '.join(TERM_KINDS)})")
    cls, n = TERM_KINDS[kind]
    if len(params) not in (n, n + 1):
        raise ValueError(f"term {kind} needs {n} parameters (+ optional height), got {len(params)}")
    height = params[n] if len(params) == n + 1 else 1.0
    return cls(name, height, *params[:n])
