"""An FLL engine lowered to flat arrays for the compiled kernels (:mod:`.fuzzy_kernels`).

:func:`lower` turns an :class:`~ocu_server.switching.fll.EngineSpec` into
:class:`~ocu_server.switching.fuzzy_kernels.EngineArrays`: term kind codes and parameters,
each rule's antecedent as a postfix program (``and`` / ``or`` / propositions with their
hedges in application order; a proposition on a disabled input is the constant 0, as in
:class:`~ocu_server.switching.fuzzy.FuzzyEngine`), the enabled blocks' rules with their
weights and activation (General, or First(n, threshold)), and per output the bin midpoints
and its terms' memberships there, computed by the SAME ``Term.membership`` calls the Python
engine makes (so the grids are identical). Conclusions on a disabled output and rules of a
disabled block are left out: the Python engine computes nothing for them either.

:class:`CompiledEngine` wraps one lowered engine with its state (lock-previous) for callers
and tests: ``CompiledEngine(spec).evaluate(**inputs)`` equals
``FuzzyEngine(spec).evaluate_detailed(**inputs).outputs`` bit for bit, and raises the same
exception type where the Python engine raises (``math.sqrt`` of a negative degree under
``somewhat``: ValueError; Centroid of an all-zero aggregate: ZeroDivisionError).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ocu_server.switching import fuzzy_kernels as fk
from ocu_server.switching.fll import EngineSpec, Expression, Operator, Proposition, parse_fll
from ocu_server.switching.fuzzy import _sample_grid
from ocu_server.switching.fuzzy_terms import Ramp, Rectangle, Trapezoid, Triangle

_KIND = {Triangle: fk.TRIANGLE, Trapezoid: fk.TRAPEZOID, Ramp: fk.RAMP,
         Rectangle: fk.RECTANGLE}
_HEDGE = {"not": fk.HEDGE_NOT, "very": fk.HEDGE_VERY, "somewhat": fk.HEDGE_SOMEWHAT}
_DEFUZZ = {"LargestOfMaximum": fk.LOM, "SmallestOfMaximum": fk.SOM, "MeanOfMaximum": fk.MOM,
           "Centroid": fk.CENTROID}


def _i64(v: list[int]) -> fk.I64:
    return np.asarray(v, dtype=np.int64).reshape(len(v))


def _f64(v: list[float]) -> fk.F64:
    return np.asarray(v, dtype=np.float64).reshape(len(v))


def _b1(v: list[bool]) -> fk.B1:
    return np.asarray(v, dtype=np.bool_).reshape(len(v))


def lower(spec: EngineSpec) -> fk.EngineArrays:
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
    return fk.EngineArrays(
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
        self.packed = fk.pack(self.arrays)
        self._names = list(spec.inputs)
        self._w = fk.workspace(self.packed)
        self._x = fk.inputs_of(self.packed, self._w)
        self._out = fk.outputs_of(self.packed, self._w)

    @classmethod
    def from_fll(cls, path: str | Path) -> CompiledEngine:
        return cls(parse_fll(Path(path).read_text(encoding="utf-8")))

    def restart(self) -> None:
        """Forget the previous output values used by ``lock-previous``."""
        fk.restart(self.packed, self._w)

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
