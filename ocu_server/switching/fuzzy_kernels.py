"""Compiled (numba) Mamdani engine and the filtered switcher's replay loop.

:func:`evaluate` is :meth:`FuzzyEngine.evaluate_detailed`'s ``outputs`` for an engine lowered
to flat arrays (:class:`EngineArrays`, built by :mod:`ocu_server.switching.fuzzy_lowered`),
and :func:`switch_ticks` is ``replay.switch_times``' loop (EMA filter, warm-up, goal gating,
lockout and the filter restart after it, decision ``output > 0`` or ``E > threshold``) with
that engine inside. Both are EXACT, i.e. bit-identical to the Python code they replace:

- the same tolerant comparisons (:mod:`ocu_server.switching.tolerance`: 1e-6 absolute, NaN
  equals NaN), NaN-ignoring ``fl_min`` / ``fl_max`` for ``and`` / ``or``, the terms'
  arithmetic written in the same order (``height * (x - a) / (b - a)``), Python's
  ``min(1.0, v)`` = ``v if v < 1.0 else 1.0``;
- implication / aggregation as ``np.fmax(ys, np.fmin(grid, degree))`` (numpy returns the
  second operand on ties and ignores a NaN operand: reproduced), the output term grids are
  the very values ``term.membership`` gave in Python;
- LOM / SOM / MOM scans with fuzzylite's order-dependent tolerant running maximum, Centroid
  accumulated left to right (``np.cumsum``);
- no ``fastmath`` (no re-association, no FMA contraction).

Where Python raises, the kernels return a status instead (``STATUS_SQRT``: ``somewhat`` of a
negative degree, ``math.sqrt`` raises; ``STATUS_ZERO_AREA``: Centroid of an all-zero
aggregate, float division by zero raises); callers then run the Python code, which raises.

A one-entry memo per output skips the aggregation and scan when the fired (term, degree)
list is the same as at the previous evaluation (exact: that step is a pure function of it;
consecutive switcher ticks on a flat part of the terms fire the same list).

Compiled functions are cached on disk (``cache=True``); :func:`warm_up` compiles / loads them.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from ocu_server.switching.tolerance import MACHEPS

F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]
B1 = npt.NDArray[np.bool_]

#: term kinds (``EngineArrays.term_kind``)
TRIANGLE, TRAPEZOID, RAMP, RECTANGLE = 0, 1, 2, 3
#: antecedent program opcodes (``EngineArrays.prog_op``)
OP_PROP, OP_ZERO, OP_AND, OP_OR = 0, 1, 2, 3
#: hedge codes, stored in the order they are applied (right to left of the rule text)
HEDGE_NOT, HEDGE_VERY, HEDGE_SOMEWHAT = 0, 1, 2
#: defuzzifier codes (``EngineArrays.out_defuzz``)
LOM, SOM, MOM, CENTROID = 0, 1, 2, 3
#: kernel status
STATUS_OK, STATUS_SQRT, STATUS_ZERO_AREA = 0, 1, 2


class EngineArrays(NamedTuple):
    """An :class:`~ocu_server.switching.fll.EngineSpec` as flat arrays.

    Input terms are numbered globally (variable ``v`` owns ``in_term_start[v]:
    in_term_start[v + 1]``); rules of the ENABLED blocks only, in order (block ``b`` owns
    ``blk_start[b]:blk_start[b + 1]``); each rule's antecedent is a postfix program
    (``prog_*``, rule ``r`` owns ``rule_prog_start[r]:rule_prog_start[r + 1]``) whose
    propositions carry their hedges (``hedges[prog_hedge_start[k]:prog_hedge_start[k + 1]]``);
    conclusions on enabled outputs only (``concl_*``, hedges likewise in ``concl_hedges``);
    output ``o`` samples ``grid_x[out_grid_start[o]:out_grid_start[o + 1]]`` and its term
    ``j`` (numbered globally) has the memberships ``oterm_grid[oterm_start[j]:...]`` there
    (same length)."""

    in_lock: B1
    in_min: F64
    in_max: F64
    in_term_start: I64
    term_kind: I64
    term_par: F64  # (n_terms, 4): a, b, c, d (Ramp / Rectangle: start, end, 0, 0)
    term_height: F64
    blk_first: B1
    blk_rules: I64
    blk_thr: F64
    blk_start: I64
    rule_weight: F64
    rule_prog_start: I64
    rule_concl_start: I64
    prog_op: I64
    prog_term: I64
    prog_hedge_start: I64
    hedges: I64
    concl_out: I64
    concl_term: I64
    concl_hedges: I64
    concl_hedge_start: I64
    out_enabled: B1
    out_lock: B1
    out_min: F64
    out_max: F64
    out_default: F64
    out_lock_prev: B1
    out_defuzz: I64
    out_grid_start: I64
    grid_x: F64
    oterm_start: I64
    oterm_grid: F64
    max_stack: int
    max_fired: int


class Workspace(NamedTuple):
    """Scratch and state of one engine: ``x`` the input values (in the spec's order),
    ``out`` the outputs after :func:`evaluate`; ``values`` / ``previous`` the engine's
    lock-previous state (NaN after a restart); the rest scratch and the memo."""

    x: F64
    out: F64
    values: F64
    previous: F64
    mu: F64
    stack: F64
    n_fired: I64
    fired_term: I64
    fired_deg: F64
    ys: F64
    memo_n: I64
    memo_term: I64
    memo_deg: F64
    memo_val: F64


def workspace(e: EngineArrays) -> Workspace:
    """Fresh scratch and state for ``e`` (restarted engine, empty memo)."""
    n_in, n_out = len(e.in_min), len(e.out_min)
    nf = max(e.max_fired, 1)
    res = int(np.max(np.diff(e.out_grid_start))) if n_out else 1
    return Workspace(
        np.zeros(n_in), np.full(n_out, np.nan), np.full(n_out, np.nan), np.full(n_out, np.nan),
        np.zeros(max(len(e.term_kind), 1)), np.zeros(max(e.max_stack, 1)),
        np.zeros(n_out, dtype=np.int64), np.zeros((n_out, nf), dtype=np.int64),
        np.zeros((n_out, nf)), np.zeros(max(res, 1)), np.full(n_out, -1, dtype=np.int64),
        np.zeros((n_out, nf), dtype=np.int64), np.zeros((n_out, nf)), np.zeros(n_out))


@numba.njit(cache=True, nogil=True, inline="always")
def _eq(a: float, b: float) -> bool:  # pragma: no cover - compiled
    return a == b or abs(a - b) < MACHEPS or (a != a and b != b)


@numba.njit(cache=True, nogil=True, inline="always")
def _lt(a: float, b: float) -> bool:  # pragma: no cover - compiled
    return not _eq(a, b) and a < b


@numba.njit(cache=True, nogil=True, inline="always")
def _gt(a: float, b: float) -> bool:  # pragma: no cover - compiled
    return not _eq(a, b) and a > b


@numba.njit(cache=True, nogil=True, inline="always")
def _le(a: float, b: float) -> bool:  # pragma: no cover - compiled
    return _eq(a, b) or a < b


@numba.njit(cache=True, nogil=True, inline="always")
def _ge(a: float, b: float) -> bool:  # pragma: no cover - compiled
    return _eq(a, b) or a > b


@numba.njit(cache=True, nogil=True)
def membership(kind: int, a: float, b: float, c: float, d: float, h: float,
               x: float) -> float:  # pragma: no cover - compiled
    """``Term.membership(x)`` of :mod:`ocu_server.switching.fuzzy_terms` (the same branches
    and arithmetic order)."""
    if x != x:
        return math.nan
    if kind == TRIANGLE:
        if _lt(x, a) or _gt(x, c):
            return h * 0.0
        if _eq(x, b):
            return h * 1.0
        if _lt(x, b):
            if a == -math.inf:
                return h * 1.0
            return h * (x - a) / (b - a)
        if c == math.inf:
            return h * 1.0
        return h * (c - x) / (c - b)
    if kind == TRAPEZOID:
        if _lt(x, a) or _gt(x, d):
            return h * 0.0
        if _lt(x, b):
            if a == -math.inf:
                return h * 1.0
            v = (x - a) / (b - a)
            return h * (v if v < 1.0 else 1.0)  # Python's min(1.0, v)
        if _le(x, c):
            return h * 1.0
        if _lt(x, d):
            if d == math.inf:
                return h * 1.0
            return h * (d - x) / (d - c)
        if d == math.inf:
            return h * 1.0
        return h * 0.0
    if kind == RAMP:  # a = start, b = end
        if _eq(a, b):
            return h * 0.0
        if _lt(a, b):
            if _le(x, a):
                return h * 0.0
            if _ge(x, b):
                return h * 1.0
            return h * (x - a) / (b - a)
        if _ge(x, a):
            return h * 0.0
        if _le(x, b):
            return h * 1.0
        return h * (a - x) / (a - b)
    # RECTANGLE: a = start, b = end
    if _ge(x, a) and _le(x, b):
        return h * 1.0
    return h * 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def _fl_min(a: float, b: float) -> float:  # pragma: no cover - compiled
    if a != a:
        return b
    if b != b:
        return a
    return a if a < b else b


@numba.njit(cache=True, nogil=True, inline="always")
def _fl_max(a: float, b: float) -> float:  # pragma: no cover - compiled
    if a != a:
        return b
    if b != b:
        return a
    return a if a > b else b


@numba.njit(cache=True, nogil=True, inline="always")
def _hedge(hedges: I64, lo: int, hi: int,
           mu: float) -> tuple[float, bool]:  # pragma: no cover - compiled
    """Apply ``hedges[lo:hi]`` (already in application order) to ``mu``; False = a
    ``somewhat`` met a negative value (``math.sqrt`` raises in Python)."""
    for k in range(lo, hi):
        h = hedges[k]
        if h == HEDGE_NOT:
            mu = 1.0 - mu
        elif h == HEDGE_VERY:
            mu = mu * mu
        else:
            if mu < 0.0:
                return mu, False
            mu = math.sqrt(mu)
    return mu, True


@numba.njit(cache=True, nogil=True)
def _defuzzify(e: EngineArrays, w: Workspace, o: int) -> tuple[float, int]:  # pragma: no cover
    """Aggregate output ``o``'s fired terms and defuzzify (before ``bound``)."""
    g0, g1 = e.out_grid_start[o], e.out_grid_start[o + 1]
    n = g1 - g0
    ys = w.ys
    for i in range(n):
        ys[i] = 0.0
    for f in range(w.n_fired[o]):
        j = w.fired_term[o, f]
        deg = w.fired_deg[o, f]
        s = e.oterm_start[j]
        for i in range(n):
            g = e.oterm_grid[s + i]
            v = g if (g < deg or deg != deg) else deg  # np.fmin(g, deg)
            y = ys[i]
            ys[i] = y if (y > v or v != v) else v  # np.fmax(y, v)
    kind = e.out_defuzz[o]
    if kind == LOM:
        ymax, xbest = -1.0, e.out_max[o]
        for i in range(n):
            y = ys[i]
            if _ge(y, ymax):
                ymax, xbest = y, e.grid_x[g0 + i]
        return xbest, STATUS_OK
    if kind == SOM:
        ymax, xbest = -1.0, e.out_min[o]
        for i in range(n):
            y = ys[i]
            if _gt(y, ymax):
                ymax, xbest = y, e.grid_x[g0 + i]
        return xbest, STATUS_OK
    if kind == MOM:
        ymax, xs_, xl_, plateau = -1.0, e.out_min[o], e.out_max[o], False
        for i in range(n):
            y = ys[i]
            x = e.grid_x[g0 + i]
            if _gt(y, ymax):
                ymax, xs_, xl_, plateau = y, x, x, True
            elif _eq(y, ymax) and plateau:
                xl_ = x
            elif _lt(y, ymax):
                plateau = False
        return (xl_ + xs_) / 2.0, STATUS_OK
    area = ys[0]
    moment = ys[0] * e.grid_x[g0]
    for i in range(1, n):
        area = area + ys[i]
        moment = moment + ys[i] * e.grid_x[g0 + i]
    if area == 0.0:
        return math.nan, STATUS_ZERO_AREA
    return moment / area, STATUS_OK


@numba.njit(cache=True, nogil=True)
def _memo_hit(w: Workspace, o: int) -> bool:  # pragma: no cover - compiled
    m = w.memo_n[o]
    if m != w.n_fired[o]:
        return False
    for f in range(m):
        if w.memo_term[o, f] != w.fired_term[o, f]:
            return False
        a, b = w.memo_deg[o, f], w.fired_deg[o, f]
        if not (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def evaluate(e: EngineArrays, w: Workspace) -> int:  # pragma: no cover - compiled
    """One engine evaluation of the inputs ``w.x``: the outputs into ``w.out`` (and the
    lock-previous state updated), as ``FuzzyEngine.evaluate_detailed``; returns a status."""
    for v in range(len(e.in_min)):
        x = w.x[v]
        if e.in_lock[v] and x == x:  # Variable.bound: min(max(x, lo), hi)
            lo, hi = e.in_min[v], e.in_max[v]
            m = lo if lo > x else x
            x = hi if hi < m else m
        for j in range(e.in_term_start[v], e.in_term_start[v + 1]):
            p = e.term_par
            w.mu[j] = membership(e.term_kind[j], p[j, 0], p[j, 1], p[j, 2], p[j, 3],
                                 e.term_height[j], x)
    n_out = len(e.out_min)
    for o in range(n_out):
        w.n_fired[o] = 0
    stack = w.stack
    for b in range(len(e.blk_first)):
        first = e.blk_first[b]
        n_trig = 0
        for r in range(e.blk_start[b], e.blk_start[b + 1]):
            sp = 0
            for k in range(e.rule_prog_start[r], e.rule_prog_start[r + 1]):
                op = e.prog_op[k]
                if op == OP_PROP:
                    h0, h1 = e.prog_hedge_start[k], e.prog_hedge_start[k + 1]
                    mu, ok = _hedge(e.hedges, h0, h1, w.mu[e.prog_term[k]])
                    if not ok:
                        return STATUS_SQRT
                    stack[sp] = mu
                    sp += 1
                elif op == OP_ZERO:
                    stack[sp] = 0.0
                    sp += 1
                else:
                    right, left = stack[sp - 1], stack[sp - 2]
                    sp -= 1
                    stack[sp - 1] = _fl_min(left, right) if op == OP_AND else \
                        _fl_max(left, right)
            degree = e.rule_weight[r] * stack[0]
            fires = _gt(degree, 0.0)
            if first:
                fires = fires and n_trig < e.blk_rules[b] and _ge(degree, e.blk_thr[b])
            if not fires:
                continue
            n_trig += 1
            for c in range(e.rule_concl_start[r], e.rule_concl_start[r + 1]):
                h0, h1 = e.concl_hedge_start[c], e.concl_hedge_start[c + 1]
                d, ok = _hedge(e.concl_hedges, h0, h1, degree)
                if not ok:
                    return STATUS_SQRT
                o = e.concl_out[c]
                f = w.n_fired[o]
                w.fired_term[o, f] = e.concl_term[c]
                w.fired_deg[o, f] = d
                w.n_fired[o] = f + 1
    for o in range(n_out):
        if not e.out_enabled[o]:
            w.out[o] = w.values[o]
            continue
        if math.isfinite(w.values[o]):
            w.previous[o] = w.values[o]
        if w.n_fired[o] > 0:
            if _memo_hit(w, o):
                result = w.memo_val[o]
            else:
                result, status = _defuzzify(e, w, o)
                if status != STATUS_OK:
                    return status
                m = w.n_fired[o]
                for f in range(m):
                    w.memo_term[o, f] = w.fired_term[o, f]
                    w.memo_deg[o, f] = w.fired_deg[o, f]
                w.memo_n[o] = m
                w.memo_val[o] = result
        elif e.out_lock_prev[o] and not math.isnan(w.previous[o]):
            result = w.previous[o]
        else:
            result = e.out_default[o]
        if e.out_lock[o] and result == result:
            lo, hi = e.out_min[o], e.out_max[o]
            m2 = lo if lo > result else result
            result = hi if hi < m2 else m2
        w.values[o] = result
        w.out[o] = result
    return STATUS_OK


@numba.njit(cache=True, nogil=True)
def switch_ticks(es: F64, cmds: F64, gated: B1, alpha: float, one_minus: float, warm_n: int,
                 lock_n: int, use_threshold: bool, thr: float, e: EngineArrays, w: Workspace,
                 i_err: int, i_speed: int, out: I64) -> tuple[int, int]:  # pragma: no cover
    """``replay.switch_times``' loop over switcher ticks ``i`` (raw error ``es[i]`` m/s,
    commanded speed ``cmds[i]`` m/s, ``gated[i]``): the indices of the switching ticks into
    ``out``; returns (how many, status). ``use_threshold``: decide ``E > thr`` (the threshold
    switcher), else ``output > 0.0`` of the engine with ``error`` = E (input ``i_err``) and
    ``speed`` = ``cmds[i]`` (input ``i_speed``). The engine state ``w`` must be restarted."""
    ema = 0.0
    warm_sum = 0.0
    warm_count = 0
    lock_left = 0
    restart = False
    count = 0
    for i in range(len(es)):
        if lock_left > 0:
            lock_left -= 1
            if lock_left == 0:
                restart = True
            continue
        if gated[i]:
            continue
        if restart:
            restart = False
            ema = 0.0
            warm_sum = 0.0
            warm_count = 0
        err = es[i]
        if warm_count < warm_n:
            warm_sum += err
            warm_count += 1
            ema = warm_sum / warm_n
            continue
        ema = alpha * err + one_minus * ema
        if use_threshold:
            switch = ema > thr
        else:
            w.x[i_err] = ema
            w.x[i_speed] = cmds[i]
            status = evaluate(e, w)
            if status != STATUS_OK:
                return count, status
            switch = w.out[0] > 0.0
        if switch:
            out[count] = i
            count += 1
            lock_left = lock_n
            if lock_n == 0:
                ema = 0.0
                warm_sum = 0.0
                warm_count = 0
    return count, STATUS_OK


_WARM = False


def warm_up(e: EngineArrays) -> float:
    """Compile (or load from numba's cache) the kernels, once per process, on ``e``; returns
    the seconds it took (0 after the first call)."""
    global _WARM
    if _WARM:
        return 0.0
    t0 = time.perf_counter()
    w = workspace(e)
    z = np.zeros(2)
    switch_ticks(z, z, np.zeros(2, dtype=np.bool_), 0.5, 0.5, 1, 1, False, 0.0, e, w, 0,
                 min(1, len(w.x) - 1), np.zeros(2, dtype=np.int64))
    evaluate(e, workspace(e))
    _WARM = True
    return time.perf_counter() - t0
