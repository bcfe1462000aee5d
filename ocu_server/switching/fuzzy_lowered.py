"""An FLL engine lowered to flat arrays for the compiled kernels (:mod:`.fuzzy_kernels`).

:func:`lower` turns an :class:`~ocu_server.switching.fll.EngineSpec` into
:class:`EngineArrays`: term kind codes and parameters,
each rule's antecedent as a postfix program (``and`` / ``or`` / propositions with their
hedges in application order; a proposition on a disabled input is the constant 0, as in
:class:`~ocu_server.switching.fuzzy.FuzzyEngine`), the enabled blocks' rules with their
weights and activation (General, or First(n, threshold)), and per output the bin midpoints
and its terms' memberships there, computed by the SAME ``Term.membership`` calls the Python
engine makes (so the grids are identical). Conclusions on a disabled output and rules of a
disabled block are left out: the Python engine computes nothing for them either.

:func:`pack` then concatenates those arrays into the two the kernels read (:class:`Packed`:
a header of section offsets, then the int and the float sections; layout constants ``H_*``
in :mod:`.fuzzy_kernels`), and :func:`workspace` makes an engine's scratch and state.

:class:`CompiledEngine` wraps one lowered engine with its state (lock-previous) for callers
and tests: ``CompiledEngine(spec).evaluate(**inputs)`` equals
``FuzzyEngine(spec).evaluate_detailed(**inputs).outputs`` bit for bit, and raises the same
exception type where the Python engine raises (``math.sqrt`` of a negative degree under
``somewhat``: ValueError; Centroid of an all-zero aggregate: ZeroDivisionError).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ocu_server.switching import fuzzy_kernels as fk
from ocu_server.switching.fll import EngineSpec, Expression, Operator, Proposition, parse_fll
from ocu_server.switching.fuzzy import _sample_grid
from ocu_server.switching.fuzzy_kernels import (
    _HEADER,
    B1,
    F64,
    H_IN_LOCK,
    H_IN_MIN,
    H_MEMO_N,
    H_N_BLK,
    H_N_FIRED,
    H_N_IN,
    H_N_OUT,
    H_NF,
    H_OUT,
    H_PREVIOUS,
    H_VALUES,
    H_WF_SIZE,
    H_WI_SIZE,
    H_X,
    I64,
)
from ocu_server.switching.fuzzy_terms import Ramp, Rectangle, Trapezoid, Triangle

_KIND = {Triangle: fk.TRIANGLE, Trapezoid: fk.TRAPEZOID, Ramp: fk.RAMP,
         Rectangle: fk.RECTANGLE}
_HEDGE = {"not": fk.HEDGE_NOT, "very": fk.HEDGE_VERY, "somewhat": fk.HEDGE_SOMEWHAT}
_DEFUZZ = {"LargestOfMaximum": fk.LOM, "SmallestOfMaximum": fk.SOM, "MeanOfMaximum": fk.MOM,
           "Centroid": fk.CENTROID}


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


#: EngineArrays fields stored in the int array ``ii`` / the float array ``ff`` (``term_par``
#: row-major, 4 per term), in this order after the header
_INT_FIELDS = ("in_lock", "in_term_start", "term_kind", "blk_first", "blk_rules", "blk_start",
               "rule_prog_start", "rule_concl_start", "prog_op", "prog_term",
               "prog_hedge_start", "hedges", "concl_out", "concl_term", "concl_hedges",
               "concl_hedge_start", "out_enabled", "out_lock", "out_lock_prev", "out_defuzz",
               "out_grid_start", "oterm_start", "oterm_lo", "oterm_hi")
_FLOAT_FIELDS = ("in_min", "in_max", "term_par", "term_height", "blk_thr", "rule_weight",
                 "out_min", "out_max", "out_default", "grid_x", "oterm_grid", "oterm_peak",
                 "oterm_sufmax")
#: workspace sections (float array ``wf`` / int array ``wi``): inputs ``x``, outputs ``out``,
#: the lock-previous state ``values`` / ``previous``, scratch and the memo
_WF_FIELDS = ("x", "out", "values", "previous", "mu", "stack", "fired_deg", "ys", "memo_deg",
              "memo_val")
_WI_FIELDS = ("n_fired", "fired_term", "memo_n", "memo_term")

class Packed(NamedTuple):
    """An engine packed for the kernels: ``ints`` (header + int sections; ``ii`` in the
    kernels) and ``floats`` (``ff``)."""

    ints: I64
    floats: F64


def pack(e: EngineArrays) -> Packed:
    """Concatenate ``e``'s arrays into :class:`Packed` (see the header constants)."""
    n_in, n_out, n_terms = len(e.in_min), len(e.out_min), len(e.term_kind)
    nf = max(e.max_fired, 1)
    res = int(np.max(np.diff(e.out_grid_start))) if n_out else 1
    head = [0] * _HEADER
    head[H_N_IN], head[H_N_OUT], head[H_N_BLK], head[H_NF] = n_in, n_out, len(e.blk_first), nf
    ints: list[I64] = []
    pos = _HEADER
    for k, name in enumerate(_INT_FIELDS):
        arr = np.asarray(getattr(e, name), dtype=np.int64).ravel()
        head[H_IN_LOCK + k] = pos
        ints.append(arr)
        pos += len(arr)
    floats: list[F64] = []
    pos = 0
    for k, name in enumerate(_FLOAT_FIELDS):
        farr = np.asarray(getattr(e, name), dtype=np.float64).ravel()
        head[H_IN_MIN + k] = pos
        floats.append(farr)
        pos += len(farr)
    sizes = {"x": n_in, "out": n_out, "values": n_out, "previous": n_out,
             "mu": max(n_terms, 1), "stack": max(e.max_stack, 1), "fired_deg": n_out * nf,
             "ys": max(res, 1), "memo_deg": n_out * nf, "memo_val": n_out,
             "n_fired": n_out, "fired_term": n_out * nf, "memo_n": n_out,
             "memo_term": n_out * nf}
    pos = 0
    for k, name in enumerate(_WF_FIELDS):
        head[H_X + k] = pos
        pos += sizes[name]
    head[H_WF_SIZE] = pos
    pos = 0
    for k, name in enumerate(_WI_FIELDS):
        head[H_N_FIRED + k] = pos
        pos += sizes[name]
    head[H_WI_SIZE] = pos
    return Packed(np.concatenate([np.asarray(head, dtype=np.int64), *ints]),
                  np.concatenate([np.zeros(0), *floats]))


class Workspace(NamedTuple):
    """Scratch and state of one packed engine (``floats`` = ``wf``, ``ints`` = ``wi`` in the
    kernels; sections in the header of ``ii``): inputs, outputs, the lock-previous state,
    scratch and the memo."""

    ints: I64
    floats: F64


def workspace(p: Packed) -> Workspace:
    """Fresh scratch and state for ``p`` (restarted engine, empty memo)."""
    w = Workspace(np.zeros(int(p.ints[H_WI_SIZE]), dtype=np.int64),
                  np.zeros(int(p.ints[H_WF_SIZE])))
    restart(p, w)
    return w


def restart(p: Packed, w: Workspace) -> None:
    """Forget the lock-previous state (NaN) and the memo."""
    n_out = int(p.ints[H_N_OUT])
    for h in (H_OUT, H_VALUES, H_PREVIOUS):
        w.floats[p.ints[h]:p.ints[h] + n_out] = np.nan
    w.ints[p.ints[H_MEMO_N]:p.ints[H_MEMO_N] + n_out] = -1


def inputs_of(p: Packed, w: Workspace) -> F64:
    """The input-value section of ``w`` (a view; write the inputs here)."""
    o = int(p.ints[H_X])
    return w.floats[o:o + int(p.ints[H_N_IN])]


def outputs_of(p: Packed, w: Workspace) -> F64:
    """The output section of ``w`` after :func:`evaluate` (a view)."""
    o = int(p.ints[H_OUT])
    return w.floats[o:o + int(p.ints[H_N_OUT])]


def _i64(v: list[int]) -> I64:
    return np.asarray(v, dtype=np.int64).reshape(len(v))


def _f64(v: list[float]) -> F64:
    return np.asarray(v, dtype=np.float64).reshape(len(v))


def _b1(v: list[bool]) -> B1:
    return np.asarray(v, dtype=np.bool_).reshape(len(v))


def lower(spec: EngineSpec) -> EngineArrays:
    """The flat-array form of ``spec`` (see the module docstring)."""
    term_index: dict[tuple[str, str], int] = {}
    kinds: list[int] = []
    pars: list[list[float]] = []
    heights: list[float] = []
    in_start = [0]
    for vname, var in spec.inputs.items():
        for tname, term in var.terms.items():
            term_index[(vname, tname)] = len(kinds)
            kinds.append(_KIND[type(term)])
            if isinstance(term, Triangle):
                pars.append([term.a, term.b, term.c, 0.0])
            elif isinstance(term, Trapezoid):
                pars.append([term.a, term.b, term.c, term.d])
            else:
                assert isinstance(term, Ramp | Rectangle)
                pars.append([term.start, term.end, 0.0, 0.0])
            heights.append(term.height)
        in_start.append(len(kinds))
    out_index = {name: i for i, name in enumerate(spec.outputs)}
    oterm_index: dict[tuple[str, str], int] = {}
    grid_x: list[float] = []
    out_start = [0]
    oterm_start: list[int] = []
    oterm_grid: list[float] = []
    oterm_lo: list[int] = []
    oterm_hi: list[int] = []
    oterm_peak: list[float] = []
    oterm_sufmax: list[float] = []
    for oname, out in spec.outputs.items():
        xs = _sample_grid(out).tolist()
        for tname, term in out.terms.items():
            oterm_index[(oname, tname)] = len(oterm_start)
            oterm_start.append(len(oterm_grid))
            g = [term.membership(x) for x in xs]
            nz = [i for i, v in enumerate(g) if v != 0.0]  # NaN counts as non-zero
            oterm_lo.append(nz[0] if nz else 0)
            oterm_hi.append(nz[-1] + 1 if nz else 0)
            suf = list(g)
            for i in range(len(suf) - 2, -1, -1):
                suf[i] = max(suf[i], suf[i + 1])
            if any(math.isnan(v) for v in g):
                suf = [math.nan] * len(g)
            oterm_peak.append(suf[0])
            oterm_sufmax.extend(suf)
            oterm_grid.extend(g)
        grid_x.extend(xs)
        out_start.append(len(grid_x))

    hedges: list[int] = []
    prog_op: list[int] = []
    prog_term: list[int] = []
    prog_hedge = [0]
    max_stack = 1

    def emit(node: Expression, depth: int) -> int:
        """Append ``node``'s postfix code; returns the stack depth it reaches."""
        if isinstance(node, Proposition):
            if spec.inputs[node.variable].enabled:
                prog_op.append(fk.OP_PROP)
                prog_term.append(term_index[(node.variable, node.term)])
                hedges.extend(_HEDGE[h] for h in reversed(node.hedges))
            else:
                prog_op.append(fk.OP_ZERO)
                prog_term.append(-1)
            prog_hedge.append(len(hedges))
            return depth + 1
        assert isinstance(node, Operator)
        top = max(emit(node.left, depth), emit(node.right, depth + 1))
        prog_op.append(fk.OP_AND if node.op == "and" else fk.OP_OR)
        prog_term.append(-1)
        prog_hedge.append(len(hedges))
        return top

    blk_first: list[bool] = []
    blk_rules: list[int] = []
    blk_thr: list[float] = []
    blk_start = [0]
    weights: list[float] = []
    rule_prog = [0]
    rule_concl = [0]
    concl_out: list[int] = []
    concl_term: list[int] = []
    concl_hedges: list[int] = []
    concl_hedge = [0]
    fired_per_out = [0] * len(spec.outputs)
    for block in spec.rule_blocks:
        if not block.enabled:
            continue
        blk_first.append(block.activation == "First")
        blk_rules.append(block.first_rules)
        blk_thr.append(block.first_threshold)
        for rule in block.rules:
            max_stack = max(max_stack, emit(rule.antecedent, 0))
            rule_prog.append(len(prog_op))
            weights.append(rule.weight)
            for concl in rule.conclusions:
                if not spec.outputs[concl.variable].enabled:
                    continue
                o = out_index[concl.variable]
                concl_out.append(o)
                concl_term.append(oterm_index[(concl.variable, concl.term)])
                concl_hedges.extend(_HEDGE[h] for h in reversed(concl.hedges))
                concl_hedge.append(len(concl_hedges))
                fired_per_out[o] += 1
            rule_concl.append(len(concl_out))
        blk_start.append(len(weights))

    ins = list(spec.inputs.values())
    outs = list(spec.outputs.values())
    return EngineArrays(
        in_lock=_b1([v.lock_range for v in ins]), in_min=_f64([v.minimum for v in ins]),
        in_max=_f64([v.maximum for v in ins]), in_term_start=_i64(in_start),
        term_kind=_i64(kinds),
        term_par=np.asarray(pars, dtype=np.float64).reshape(len(pars), 4),
        term_height=_f64(heights), blk_first=_b1(blk_first), blk_rules=_i64(blk_rules),
        blk_thr=_f64(blk_thr), blk_start=_i64(blk_start), rule_weight=_f64(weights),
        rule_prog_start=_i64(rule_prog), rule_concl_start=_i64(rule_concl),
        prog_op=_i64(prog_op), prog_term=_i64(prog_term), prog_hedge_start=_i64(prog_hedge),
        hedges=_i64(hedges), concl_out=_i64(concl_out), concl_term=_i64(concl_term),
        concl_hedges=_i64(concl_hedges),
        concl_hedge_start=_i64(concl_hedge), out_enabled=_b1([o.enabled for o in outs]),
        out_lock=_b1([o.lock_range for o in outs]), out_min=_f64([o.minimum for o in outs]),
        out_max=_f64([o.maximum for o in outs]), out_default=_f64([o.default for o in outs]),
        out_lock_prev=_b1([o.lock_previous for o in outs]),
        out_defuzz=_i64([_DEFUZZ[str(o.defuzzifier)] for o in outs]),
        out_grid_start=_i64(out_start), grid_x=_f64(grid_x), oterm_start=_i64(oterm_start),
        oterm_grid=_f64(oterm_grid), oterm_lo=_i64(oterm_lo),
        oterm_hi=_i64(oterm_hi), oterm_peak=_f64(oterm_peak),
        oterm_sufmax=_f64(oterm_sufmax), max_stack=max_stack,
        max_fired=max(fired_per_out, default=0))


def raise_for(status: int) -> None:
    """Raise what the Python engine raises where a kernel returned ``status`` (not OK)."""
    if status == fk.STATUS_SQRT:
        raise ValueError("math domain error")  # math.sqrt of a negative degree (somewhat)
    if status == fk.STATUS_ZERO_AREA:
        raise ZeroDivisionError("float division by zero")  # Centroid of zero area
    raise RuntimeError(f"fuzzy kernel status {status}")


class CompiledEngine:
    """The compiled counterpart of :class:`~ocu_server.switching.fuzzy.FuzzyEngine` (the
    same outputs, bit for bit; stateful only through ``lock-previous``)."""

    def __init__(self, spec: EngineSpec) -> None:
        self.spec = spec
        self.arrays = lower(spec)
        self.packed = pack(self.arrays)
        self._names = list(spec.inputs)
        self._w = workspace(self.packed)
        self._x = inputs_of(self.packed, self._w)
        self._out = outputs_of(self.packed, self._w)

    @classmethod
    def from_fll(cls, path: str | Path) -> CompiledEngine:
        return cls(parse_fll(Path(path).read_text(encoding="utf-8")))

    def restart(self) -> None:
        """Forget the previous output values used by ``lock-previous``."""
        restart(self.packed, self._w)

    def evaluate(self, **inputs: float) -> dict[str, float]:
        """All outputs for the given inputs (keyword = input variable; all of them)."""
        if sorted(inputs) != sorted(self._names):
            raise TypeError(f"inputs must be exactly {self._names}")
        for i, n in enumerate(self._names):
            self._x[i] = float(inputs[n])
        p, w = self.packed, self._w
        status = fk.evaluate(p.ints, p.floats, w.ints, w.floats)
        if status != fk.STATUS_OK:
            raise_for(status)
        return {n: float(v) for n, v in zip(self.spec.outputs, self._out, strict=True)}


def warm_up(engine: CompiledEngine) -> float:
    """Compile (or load from numba's cache) the kernels on ``engine``; the seconds it took."""
    p, w = engine.packed, workspace(engine.packed)
    return fk.warm_up(p.ints, p.floats, w.ints, w.floats)
