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
    oterm_lo: I64  # the term's support on its grid: bins lo:hi are all its non-zero ones
    oterm_hi: I64
    oterm_peak: F64  # the largest grid membership of the term (NaN if its grid has a NaN)
    oterm_sufmax: F64  # like oterm_grid: max(grid[i:]) of the term (NaN if any NaN)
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


@numba.njit(cache=True, nogil=True)
def _lom_fast(e: EngineArrays, w: Workspace, o: int) -> tuple[bool, float]:  # pragma: no cover
    """Largest of maximum without aggregating the bins: (True, x) when the exact shortcut
    applies, else (False, NaN) and the caller runs the full scan.

    With no NaN, the aggregate is Y_i = max(0, max_f min(g_fi, d_f)) (``fmin`` / ``fmax``
    select one operand) and its maximum M = max(0, max_f min(peak_f, d_f)). The full scan
    (``ymax`` starts at -1 and is always some Y <= M) takes the LAST bin j with Y_j == M =
    the last bin where a term with min(peak_f, d_f) == M has g_fi >= M (a binary search on
    the term's suffix maximum), and takes none after it if max_{i > j} Y_i = max(0, max_f
    min(sufmax_f[j + 1], d_f)) is below M by at least the tolerance (``M - y`` is monotone
    in y); then the result is x_j. All-zero aggregate: the scan ends on the last bin."""
    g0 = e.out_grid_start[o]
    n = e.out_grid_start[o + 1] - g0
    nf = w.n_fired[o]
    fired_term, fired_deg = w.fired_term, w.fired_deg
    peak, suf, start = e.oterm_peak, e.oterm_sufmax, e.oterm_start
    top = 0.0
    for f in range(nf):
        d = fired_deg[o, f]
        pk = peak[fired_term[o, f]]
        if d != d or pk != pk:
            return False, math.nan
        m = pk if pk < d else d
        if m > top:
            top = m
    if top == 0.0:
        return True, e.grid_x[g0 + n - 1]
    last = -1
    for f in range(nf):
        d = fired_deg[o, f]
        j = fired_term[o, f]
        pk = peak[j]
        if (pk if pk < d else d) != top:
            continue
        s0 = start[j]
        lo, hi = 0, n  # suf[s0 + lo] >= top; the answer is in [lo, hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if suf[s0 + mid] >= top:
                lo = mid
            else:
                hi = mid
        if lo > last:
            last = lo
    if last < n - 1:
        tail = 0.0
        for f in range(nf):
            d = fired_deg[o, f]
            v = suf[start[fired_term[o, f]] + last + 1]
            m = v if v < d else d
            if m > tail:
                tail = m
        if not (top - tail >= MACHEPS):
            return False, math.nan
    return True, e.grid_x[g0 + last]


@numba.njit(cache=True, nogil=True)
def _defuzzify(e: EngineArrays, w: Workspace, o: int) -> tuple[float, int]:  # pragma: no cover
    """Aggregate output ``o``'s fired terms and defuzzify (before ``bound``)."""
    kind = e.out_defuzz[o]
    if kind == LOM:
        found, x = _lom_fast(e, w, o)
        if found:
            return x, STATUS_OK
    g0 = e.out_grid_start[o]
    n = e.out_grid_start[o + 1] - g0
    ys, grid_x = w.ys, e.grid_x
    fired_term, fired_deg = w.fired_term, w.fired_deg
    t_lo, t_hi, start, grid = e.oterm_lo, e.oterm_hi, e.oterm_start, e.oterm_grid
    for i in range(n):
        ys[i] = 0.0
    for f in range(w.n_fired[o]):
        j = fired_term[o, f]
        deg = fired_deg[o, f]
        s = start[j]
        # Outside a term's support (grid exactly +-0) a bin changes at most the sign of a
        # zero: skipped except for Centroid, whose sums could show that sign.
        lo, hi = (0, n) if kind == CENTROID else (t_lo[j], t_hi[j])
        for i in range(lo, hi):
            g = grid[s + i]
            v = g if (g < deg or deg != deg) else deg  # np.fmin(g, deg)
            y = ys[i]
            ys[i] = y if (y > v or v != v) else v  # np.fmax(y, v)
    if kind == LOM:
        ymax, xbest = -1.0, e.out_max[o]
        for i in range(n):
            y = ys[i]
            if _ge(y, ymax):
                ymax, xbest = y, grid_x[g0 + i]
        return xbest, STATUS_OK
    if kind == SOM:
        ymax, xbest = -1.0, e.out_min[o]
        for i in range(n):
            y = ys[i]
            if _gt(y, ymax):
                ymax, xbest = y, grid_x[g0 + i]
        return xbest, STATUS_OK
    if kind == MOM:
        ymax, xs_, xl_, plateau = -1.0, e.out_min[o], e.out_max[o], False
        for i in range(n):
            y = ys[i]
            x = grid_x[g0 + i]
            if _gt(y, ymax):
                ymax, xs_, xl_, plateau = y, x, x, True
            elif _eq(y, ymax) and plateau:
                xl_ = x
            elif _lt(y, ymax):
                plateau = False
        return (xl_ + xs_) / 2.0, STATUS_OK
    area = ys[0]
    moment = ys[0] * grid_x[g0]
    for i in range(1, n):
        area = area + ys[i]
        moment = moment + ys[i] * grid_x[g0 + i]
    if area == 0.0:
        return math.nan, STATUS_ZERO_AREA
    return moment / area, STATUS_OK


@numba.njit(cache=True, nogil=True)
def _memo_hit(w: Workspace, o: int) -> bool:  # pragma: no cover - compiled
    m = w.memo_n[o]
    if m != w.n_fired[o]:
        return False
    memo_term, memo_deg, fired_term, fired_deg = w.memo_term, w.memo_deg, w.fired_term, \
        w.fired_deg
    for f in range(m):
        if memo_term[o, f] != fired_term[o, f]:
            return False
        a, b = memo_deg[o, f], fired_deg[o, f]
        if not (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)):
            return False
    return True


@numba.njit(cache=True, nogil=True)
def evaluate(e: EngineArrays, w: Workspace) -> int:  # pragma: no cover - compiled
    """One engine evaluation of the inputs ``w.x``: the outputs into ``w.out`` (and the
    lock-previous state updated), as ``FuzzyEngine.evaluate_detailed``; returns a status.

    (Arrays are taken out of the tuples once, before the loops: a tuple field read inside a
    loop costs a reference-count update each time.)"""
    xin, mu_, stack = w.x, w.mu, w.stack
    in_lock, in_min, in_max, in_start = e.in_lock, e.in_min, e.in_max, e.in_term_start
    kinds, par, height = e.term_kind, e.term_par, e.term_height
    for v in range(len(in_min)):
        x = xin[v]
        if in_lock[v] and x == x:  # Variable.bound: min(max(x, lo), hi)
            lo, hi = in_min[v], in_max[v]
            m = lo if lo > x else x
            x = hi if hi < m else m
        for j in range(in_start[v], in_start[v + 1]):
            mu_[j] = membership(kinds[j], par[j, 0], par[j, 1], par[j, 2], par[j, 3],
                                height[j], x)
    n_out = len(e.out_min)
    n_fired, fired_term, fired_deg = w.n_fired, w.fired_term, w.fired_deg
    for o in range(n_out):
        n_fired[o] = 0
    blk_first, blk_rules, blk_thr, blk_start = e.blk_first, e.blk_rules, e.blk_thr, e.blk_start
    weight, prog_start, concl_start = e.rule_weight, e.rule_prog_start, e.rule_concl_start
    ops, prog_term, ph_start, hedges = e.prog_op, e.prog_term, e.prog_hedge_start, e.hedges
    c_out, c_term, ch_start, c_hedges = e.concl_out, e.concl_term, e.concl_hedge_start, \
        e.concl_hedges
    for b in range(len(blk_first)):
        first = blk_first[b]
        n_trig = 0
        for r in range(blk_start[b], blk_start[b + 1]):
            sp = 0
            for k in range(prog_start[r], prog_start[r + 1]):
                op = ops[k]
                if op == OP_PROP:
                    mu = mu_[prog_term[k]]
                    for q in range(ph_start[k], ph_start[k + 1]):  # hedges, in order
                        h = hedges[q]
                        if h == HEDGE_NOT:
                            mu = 1.0 - mu
                        elif h == HEDGE_VERY:
                            mu = mu * mu
                        elif mu < 0.0:  # somewhat: math.sqrt raises in Python
                            return STATUS_SQRT
                        else:
                            mu = math.sqrt(mu)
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
            degree = weight[r] * stack[0]
            fires = _gt(degree, 0.0)
            if first:
                fires = fires and n_trig < blk_rules[b] and _ge(degree, blk_thr[b])
            if not fires:
                continue
            n_trig += 1
            for c in range(concl_start[r], concl_start[r + 1]):
                d = degree
                for q in range(ch_start[c], ch_start[c + 1]):
                    h = c_hedges[q]
                    if h == HEDGE_NOT:
                        d = 1.0 - d
                    elif h == HEDGE_VERY:
                        d = d * d
                    elif d < 0.0:
                        return STATUS_SQRT
                    else:
                        d = math.sqrt(d)
                o = c_out[c]
                f = n_fired[o]
                fired_term[o, f] = c_term[c]
                fired_deg[o, f] = d
                n_fired[o] = f + 1
    out, values, previous = w.out, w.values, w.previous
    memo_n, memo_term, memo_deg, memo_val = w.memo_n, w.memo_term, w.memo_deg, w.memo_val
    for o in range(n_out):
        if not e.out_enabled[o]:
            out[o] = values[o]
            continue
        if math.isfinite(values[o]):
            previous[o] = values[o]
        if n_fired[o] > 0:
            if _memo_hit(w, o):
                result = memo_val[o]
            else:
                result, status = _defuzzify(e, w, o)
                if status != STATUS_OK:
                    return status
                m = n_fired[o]
                for f in range(m):
                    memo_term[o, f] = fired_term[o, f]
                    memo_deg[o, f] = fired_deg[o, f]
                memo_n[o] = m
                memo_val[o] = result
        elif e.out_lock_prev[o] and not math.isnan(previous[o]):
            result = previous[o]
        else:
            result = e.out_default[o]
        if e.out_lock[o] and result == result:
            lo, hi = e.out_min[o], e.out_max[o]
            m2 = lo if lo > result else result
            result = hi if hi < m2 else m2
        values[o] = result
        out[o] = result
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
    xin, wout = w.x, w.out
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
            xin[i_err] = ema
            xin[i_speed] = cmds[i]
            status = evaluate(e, w)
            if status != STATUS_OK:
                return count, status
            switch = wout[0] > 0.0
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
