"""Compiled (numba) Mamdani engine and the filtered switcher's replay loop.

:func:`evaluate` is :meth:`FuzzyEngine.evaluate_detailed`'s ``outputs`` for an engine lowered
and packed into flat arrays by :mod:`ocu_server.switching.fuzzy_lowered` (layout below),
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
aggregate, float division by zero raises); callers raise the same exception
(``fuzzy_lowered.raise_for``). Evaluation stops at the same point as in Python, so the state
left behind is the same too.

A one-entry memo per output skips the aggregation and scan when the fired (term, degree)
list is the same as at the previous evaluation (exact: that step is a pure function of it;
consecutive switcher ticks on a flat part of the terms fire the same list); the largest of
maximum takes an exact shortcut (:func:`_lom_fast`).

Compiled functions are cached on disk (``cache=True``); :func:`warm_up` compiles / loads them.
"""

from __future__ import annotations

import math
import time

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


# -- layout of the packed engine (built by fuzzy_lowered.pack) ------------------------------
# Everything is in two arrays, ``ii`` (int64) and ``ff`` (float64), and the workspace in two,
# ``wi`` / ``wf``: a kernel reading a tuple of arrays pays a reference-count update per array
# and call, which cost more than the engine itself.

# Header of ``ii``: counts, then the offset of every section above (ints in ii, floats in ff,
# workspace in wi / wf).
(H_N_IN, H_N_OUT, H_N_BLK, H_NF, H_WF_SIZE, H_WI_SIZE,
 H_IN_LOCK, H_IN_TERM_START, H_TERM_KIND, H_BLK_FIRST, H_BLK_RULES, H_BLK_START,
 H_RULE_PROG_START, H_RULE_CONCL_START, H_PROG_OP, H_PROG_TERM, H_PROG_HEDGE_START, H_HEDGES,
 H_CONCL_OUT, H_CONCL_TERM, H_CONCL_HEDGES, H_CONCL_HEDGE_START, H_OUT_ENABLED, H_OUT_LOCK,
 H_OUT_LOCK_PREV, H_OUT_DEFUZZ, H_OUT_GRID_START, H_OTERM_START, H_OTERM_LO, H_OTERM_HI,
 H_IN_MIN, H_IN_MAX, H_TERM_PAR, H_TERM_HEIGHT, H_BLK_THR, H_RULE_WEIGHT, H_OUT_MIN, H_OUT_MAX,
 H_OUT_DEFAULT, H_GRID_X, H_OTERM_GRID, H_OTERM_PEAK, H_OTERM_SUFMAX,
 H_X, H_OUT, H_VALUES, H_PREVIOUS, H_MU, H_STACK, H_FIRED_DEG, H_YS, H_MEMO_DEG, H_MEMO_VAL,
 H_N_FIRED, H_FIRED_TERM, H_MEMO_N, H_MEMO_TERM, _HEADER) = range(58)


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
def _lom_fast(ii: I64, ff: F64, wi: I64, wf: F64, o: int
              ) -> tuple[bool, float]:  # pragma: no cover - compiled
    """Largest of maximum without aggregating the bins: (True, x) when the exact shortcut
    applies, else (False, NaN) and the caller runs the full scan.

    With no NaN, the aggregate is Y_i = max(0, max_f min(g_fi, d_f)) (``fmin`` / ``fmax``
    select one operand) and its maximum M = max(0, max_f min(peak_f, d_f)). The full scan
    (``ymax`` starts at -1 and is always some Y <= M) takes the LAST bin j with Y_j == M =
    the last bin where a term with min(peak_f, d_f) == M has g_fi >= M (a binary search on
    the term's suffix maximum), and takes none after it if max_{i > j} Y_i = max(0, max_f
    min(sufmax_f[j + 1], d_f)) is below M by at least the tolerance (``M - y`` is monotone
    in y); then the result is x_j. All-zero aggregate: the scan ends on the last bin."""
    g0 = ii[ii[H_OUT_GRID_START] + o]
    n = ii[ii[H_OUT_GRID_START] + o + 1] - g0
    nf = wi[ii[H_N_FIRED] + o]
    row = o * ii[H_NF]
    o_ft, o_fd = ii[H_FIRED_TERM] + row, ii[H_FIRED_DEG] + row
    o_peak, o_suf, o_start = ii[H_OTERM_PEAK], ii[H_OTERM_SUFMAX], ii[H_OTERM_START]
    top = 0.0
    for f in range(nf):
        d = wf[o_fd + f]
        pk = ff[o_peak + wi[o_ft + f]]
        if d != d or pk != pk:
            return False, math.nan
        m = pk if pk < d else d
        if m > top:
            top = m
    o_x = ii[H_GRID_X] + g0
    if top == 0.0:
        return True, ff[o_x + n - 1]
    last = -1
    for f in range(nf):
        d = wf[o_fd + f]
        j = wi[o_ft + f]
        pk = ff[o_peak + j]
        if (pk if pk < d else d) != top:
            continue
        s0 = o_suf + ii[o_start + j]
        lo, hi = 0, n  # ff[s0 + lo] >= top; the answer is in [lo, hi)
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if ff[s0 + mid] >= top:
                lo = mid
            else:
                hi = mid
        if lo > last:
            last = lo
    if last < n - 1:
        tail = 0.0
        for f in range(nf):
            d = wf[o_fd + f]
            v = ff[o_suf + ii[o_start + wi[o_ft + f]] + last + 1]
            m = v if v < d else d
            if m > tail:
                tail = m
        if not (top - tail >= MACHEPS):
            return False, math.nan
    return True, ff[o_x + last]


@numba.njit(cache=True, nogil=True)
def _defuzzify(ii: I64, ff: F64, wi: I64, wf: F64, o: int
               ) -> tuple[float, int]:  # pragma: no cover - compiled
    """Aggregate output ``o``'s fired terms and defuzzify (before ``bound``)."""
    kind = ii[ii[H_OUT_DEFUZZ] + o]
    if kind == LOM:
        found, x = _lom_fast(ii, ff, wi, wf, o)
        if found:
            return x, STATUS_OK
    g0 = ii[ii[H_OUT_GRID_START] + o]
    n = ii[ii[H_OUT_GRID_START] + o + 1] - g0
    o_x = ii[H_GRID_X] + g0
    ys = ii[H_YS]
    row = o * ii[H_NF]
    o_ft, o_fd = ii[H_FIRED_TERM] + row, ii[H_FIRED_DEG] + row
    o_lo, o_hi = ii[H_OTERM_LO], ii[H_OTERM_HI]
    o_start, o_grid = ii[H_OTERM_START], ii[H_OTERM_GRID]
    for i in range(n):
        wf[ys + i] = 0.0
    for f in range(wi[ii[H_N_FIRED] + o]):
        j = wi[o_ft + f]
        deg = wf[o_fd + f]
        s = o_grid + ii[o_start + j]
        # Outside a term's support (grid exactly +-0) a bin changes at most the sign of a
        # zero: skipped except for Centroid, whose sums could show that sign.
        lo, hi = (0, n) if kind == CENTROID else (ii[o_lo + j], ii[o_hi + j])
        for i in range(lo, hi):
            g = ff[s + i]
            v = g if (g < deg or deg != deg) else deg  # np.fmin(g, deg)
            y = wf[ys + i]
            wf[ys + i] = y if (y > v or v != v) else v  # np.fmax(y, v)
    if kind == LOM:
        ymax, xbest = -1.0, ff[ii[H_OUT_MAX] + o]
        for i in range(n):
            y = wf[ys + i]
            if _ge(y, ymax):
                ymax, xbest = y, ff[o_x + i]
        return xbest, STATUS_OK
    if kind == SOM:
        ymax, xbest = -1.0, ff[ii[H_OUT_MIN] + o]
        for i in range(n):
            y = wf[ys + i]
            if _gt(y, ymax):
                ymax, xbest = y, ff[o_x + i]
        return xbest, STATUS_OK
    if kind == MOM:
        ymax, xs_, xl_, plateau = -1.0, ff[ii[H_OUT_MIN] + o], ff[ii[H_OUT_MAX] + o], False
        for i in range(n):
            y = wf[ys + i]
            x = ff[o_x + i]
            if _gt(y, ymax):
                ymax, xs_, xl_, plateau = y, x, x, True
            elif _eq(y, ymax) and plateau:
                xl_ = x
            elif _lt(y, ymax):
                plateau = False
        return (xl_ + xs_) / 2.0, STATUS_OK
    area = wf[ys]
    moment = wf[ys] * ff[o_x]
    for i in range(1, n):
        area = area + wf[ys + i]
        moment = moment + wf[ys + i] * ff[o_x + i]
    if area == 0.0:
        return math.nan, STATUS_ZERO_AREA
    return moment / area, STATUS_OK


@numba.njit(cache=True, nogil=True)
def evaluate(ii: I64, ff: F64, wi: I64, wf: F64) -> int:  # pragma: no cover
    """One engine evaluation of the inputs (workspace section ``x``): the outputs into
    section ``out`` (and the lock-previous state updated), as
    ``FuzzyEngine.evaluate_detailed``; returns a status."""
    o_xin, o_mu, stack = ii[H_X], ii[H_MU], ii[H_STACK]
    o_lock, o_min, o_max, o_ts = ii[H_IN_LOCK], ii[H_IN_MIN], ii[H_IN_MAX], ii[H_IN_TERM_START]
    o_kind, o_par, o_h = ii[H_TERM_KIND], ii[H_TERM_PAR], ii[H_TERM_HEIGHT]
    for v in range(ii[H_N_IN]):
        x = wf[o_xin + v]
        if ii[o_lock + v] != 0 and x == x:  # Variable.bound: min(max(x, lo), hi)
            lo, hi = ff[o_min + v], ff[o_max + v]
            m = lo if lo > x else x
            x = hi if hi < m else m
        for j in range(ii[o_ts + v], ii[o_ts + v + 1]):
            q = o_par + 4 * j
            wf[o_mu + j] = membership(ii[o_kind + j], ff[q], ff[q + 1], ff[q + 2], ff[q + 3],
                                      ff[o_h + j], x)
    n_out, nf = ii[H_N_OUT], ii[H_NF]
    o_nf, o_ft, o_fd = ii[H_N_FIRED], ii[H_FIRED_TERM], ii[H_FIRED_DEG]
    for o in range(n_out):
        wi[o_nf + o] = 0
    o_bfirst, o_brules, o_bthr, o_bstart = ii[H_BLK_FIRST], ii[H_BLK_RULES], ii[H_BLK_THR], \
        ii[H_BLK_START]
    o_w, o_ps, o_cs = ii[H_RULE_WEIGHT], ii[H_RULE_PROG_START], ii[H_RULE_CONCL_START]
    o_op, o_pt, o_phs, o_hed = ii[H_PROG_OP], ii[H_PROG_TERM], ii[H_PROG_HEDGE_START], \
        ii[H_HEDGES]
    o_cout, o_cterm, o_chs, o_ched = ii[H_CONCL_OUT], ii[H_CONCL_TERM], ii[H_CONCL_HEDGE_START], \
        ii[H_CONCL_HEDGES]
    for b in range(ii[H_N_BLK]):
        first = ii[o_bfirst + b] != 0
        n_trig = 0
        for r in range(ii[o_bstart + b], ii[o_bstart + b + 1]):
            sp = 0
            for k in range(ii[o_ps + r], ii[o_ps + r + 1]):
                op = ii[o_op + k]
                if op == OP_PROP:
                    mu = wf[o_mu + ii[o_pt + k]]
                    for q in range(ii[o_phs + k], ii[o_phs + k + 1]):  # hedges, in order
                        h = ii[o_hed + q]
                        if h == HEDGE_NOT:
                            mu = 1.0 - mu
                        elif h == HEDGE_VERY:
                            mu = mu * mu
                        elif mu < 0.0:  # somewhat: math.sqrt raises in Python
                            return STATUS_SQRT
                        else:
                            mu = math.sqrt(mu)
                    wf[stack + sp] = mu
                    sp += 1
                elif op == OP_ZERO:
                    wf[stack + sp] = 0.0
                    sp += 1
                else:
                    right, left = wf[stack + sp - 1], wf[stack + sp - 2]
                    sp -= 1
                    wf[stack + sp - 1] = _fl_min(left, right) if op == OP_AND else \
                        _fl_max(left, right)
            degree = ff[o_w + r] * wf[stack]
            fires = _gt(degree, 0.0)
            if first:
                fires = fires and n_trig < ii[o_brules + b] and _ge(degree, ff[o_bthr + b])
            if not fires:
                continue
            n_trig += 1
            for c in range(ii[o_cs + r], ii[o_cs + r + 1]):
                d = degree
                for q in range(ii[o_chs + c], ii[o_chs + c + 1]):
                    h = ii[o_ched + q]
                    if h == HEDGE_NOT:
                        d = 1.0 - d
                    elif h == HEDGE_VERY:
                        d = d * d
                    elif d < 0.0:
                        return STATUS_SQRT
                    else:
                        d = math.sqrt(d)
                o = ii[o_cout + c]
                f = wi[o_nf + o]
                wi[o_ft + o * nf + f] = ii[o_cterm + c]
                wf[o_fd + o * nf + f] = d
                wi[o_nf + o] = f + 1
    o_out, o_val, o_prev = ii[H_OUT], ii[H_VALUES], ii[H_PREVIOUS]
    o_mn, o_mt, o_md, o_mv = ii[H_MEMO_N], ii[H_MEMO_TERM], ii[H_MEMO_DEG], ii[H_MEMO_VAL]
    for o in range(n_out):
        value = wf[o_val + o]
        if ii[ii[H_OUT_ENABLED] + o] == 0:
            wf[o_out + o] = value
            continue
        if math.isfinite(value):
            wf[o_prev + o] = value
        m = wi[o_nf + o]
        if m > 0:
            hit = wi[o_mn + o] == m
            if hit:
                for f in range(m):
                    a, b2 = wf[o_md + o * nf + f], wf[o_fd + o * nf + f]
                    if wi[o_mt + o * nf + f] != wi[o_ft + o * nf + f] or not (
                            a == b2 and math.copysign(1.0, a) == math.copysign(1.0, b2)):
                        hit = False
                        break
            if hit:
                result = wf[o_mv + o]
            else:
                result, status = _defuzzify(ii, ff, wi, wf, o)
                if status != STATUS_OK:
                    return status
                for f in range(m):
                    wi[o_mt + o * nf + f] = wi[o_ft + o * nf + f]
                    wf[o_md + o * nf + f] = wf[o_fd + o * nf + f]
                wi[o_mn + o] = m
                wf[o_mv + o] = result
        elif ii[ii[H_OUT_LOCK_PREV] + o] != 0 and not math.isnan(wf[o_prev + o]):
            result = wf[o_prev + o]
        else:
            result = ff[ii[H_OUT_DEFAULT] + o]
        if ii[ii[H_OUT_LOCK] + o] != 0 and result == result:
            lo, hi = ff[ii[H_OUT_MIN] + o], ff[ii[H_OUT_MAX] + o]
            m2 = lo if lo > result else result
            result = hi if hi < m2 else m2
        wf[o_val + o] = result
        wf[o_out + o] = result
    return STATUS_OK


@numba.njit(cache=True, nogil=True)
def switch_ticks(es: F64, cmds: F64, gated: B1, alpha: float, one_minus: float, warm_n: int,
                 lock_n: int, use_threshold: bool, thr: float, ii: I64, ff: F64,
                 wi: I64, wf: F64, i_err: int, i_speed: int,
                 out: I64) -> tuple[int, int]:  # pragma: no cover - compiled
    """``replay.switch_times``' loop over switcher ticks ``i`` (raw error ``es[i]`` m/s,
    commanded speed ``cmds[i]`` m/s, ``gated[i]``): the indices of the switching ticks into
    ``out``; returns (how many, status). ``use_threshold``: decide ``E > thr`` (the threshold
    switcher), else ``output > 0.0`` of the packed engine ``ii, ff`` with ``error`` = E (input
    ``i_err``) and ``speed`` = ``cmds[i]`` (input ``i_speed``); its workspace ``wi, wf``
    must be restarted."""
    o_x, o_out = ii[H_X], ii[H_OUT]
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
            wf[o_x + i_err] = ema
            wf[o_x + i_speed] = cmds[i]
            status = evaluate(ii, ff, wi, wf)
            if status != STATUS_OK:
                return count, status
            switch = wf[o_out] > 0.0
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


def warm_up(ii: I64, ff: F64, wi: I64, wf: F64) -> float:
    """Compile (or load from numba's cache) the kernels, once per process, on a packed engine
    and its workspace (which is used as scratch: restart it afterwards); returns the seconds
    it took (0 after the first call)."""
    global _WARM
    if _WARM:
        return 0.0
    t0 = time.perf_counter()
    z = np.zeros(2)
    switch_ticks(z, z, np.zeros(2, dtype=np.bool_), 0.5, 0.5, 1, 1, False, 0.0, ii, ff, wi, wf,
                 0, min(1, int(ii[H_N_IN]) - 1), np.zeros(2, dtype=np.int64))
    evaluate(ii, ff, wi, wf)
    _WARM = True
    return time.perf_counter() - t0
