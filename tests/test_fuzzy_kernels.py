"""The compiled engine and replay loop (switching/fuzzy_kernels.py) against the Python ones.

Bit-for-bit: every output of :class:`CompiledEngine` equals ``FuzzyEngine.evaluate_detailed``'s
(same bits, NaN = NaN, the same exception type where Python raises), on the shipped rule
bases and on randomly generated ones (all term kinds, hedges, and/or, weights, First
activation, every defuzzifier, lock-range, lock-previous, disabled variables and blocks), at
inputs on and within 1e-6 of the vertices, out of range, NaN and infinite; and the compiled
``switch_times`` equals the Python loop it replaced and the switcher's own per-tick decisions
(``run_switcher(keep_decisions=True)``).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from ocu_server.experiment.replay import ReplayInputs, run_switcher, switch_times
from ocu_server.switching import EmicsConfig, ThresholdConfig
from ocu_server.switching.fll import parse_fll
from ocu_server.switching.fuzzy import SHIPPED_FLL, FuzzyEngine
from ocu_server.switching.fuzzy_lowered import CompiledEngine

ROOT = Path(__file__).resolve().parents[1]
SWITCHERS = ROOT / "ocu_server" / "switching" / "switchers"
OFFSETS = (0.0, 5e-7, -5e-7, 1e-6, -1e-6, 1.0000001e-6, -1.0000001e-6, 9.999999e-7, 3e-6)


def _bits(x: float) -> bytes:
    return b"nan" if math.isnan(x) else struct.pack("<d", x)


def _probe_values(spec_text: str, rng: np.random.Generator, n: int) -> dict[str, list[float]]:
    """Per input: its vertices +- the offsets around 1e-6, range ends, out-of-range values,
    NaN, infinities and uniform values, shuffled to ``n``."""
    spec = parse_fll(spec_text)
    out: dict[str, list[float]] = {}
    for name, var in spec.inputs.items():
        pts = [var.minimum, var.maximum]
        for term in var.terms.values():
            pts += [float(getattr(term, f)) for f in ("a", "b", "c", "d", "start", "end")
                    if hasattr(term, f)]
        pts = [p for p in pts if math.isfinite(p)] or [0.0]
        lo, hi = min(pts), max(pts)
        span = max(hi - lo, 1e-3)
        vals = [p + o for p in pts for o in OFFSETS]
        vals += [math.nan, math.inf, -math.inf, lo - span, hi + span, -0.0, 0.0]
        vals += rng.uniform(lo - 0.2 * span, hi + 0.2 * span, max(n - len(vals), 0)).tolist()
        picks = rng.choice(len(vals), size=n)
        out[name] = [float(vals[i]) for i in picks]
    return out


def _compare(text: str, n: int, seed: int) -> int:
    """Evaluate both engines on the same input sequence (state carries over); returns how
    many evaluations raised (in both)."""
    py = FuzzyEngine.from_fll_text(text)
    cc = CompiledEngine(parse_fll(text))
    rng = np.random.default_rng(seed)
    vals = _probe_values(text, rng, n)
    raised = 0
    for i in range(n):
        inputs = {k: v[i] for k, v in vals.items()}
        try:
            want = py.evaluate_detailed(**inputs).outputs
        except (ValueError, ZeroDivisionError) as exc:
            with pytest.raises(type(exc)):
                cc.evaluate(**inputs)
            raised += 1
            continue
        got = cc.evaluate(**inputs)
        assert list(got) == list(want)
        for name in want:
            assert _bits(got[name]) == _bits(want[name]), (text, inputs, name, got, want)
    return raised


@pytest.mark.parametrize("path", [SHIPPED_FLL, SWITCHERS / "ca.fll", SWITCHERS / "hier.fll"],
                         ids=["emics", "ca", "hier"])
def test_shipped_rule_bases_bit_identical(path: Path) -> None:
    assert _compare(path.read_text(), 4000, seed=len(path.name)) == 0


def test_emics_dense_grid_bit_identical() -> None:
    """Every (error, speed) of a fine grid over and beyond the ranges."""
    py = FuzzyEngine.from_fll(SHIPPED_FLL)
    cc = CompiledEngine.from_fll(SHIPPED_FLL)
    for e in np.linspace(-0.01, 0.11, 241):
        for s in np.linspace(-0.45, 0.45, 91):
            want = py.evaluate(error=float(e), speed=float(s))
            got = cc.evaluate(error=float(e), speed=float(s))["change_LOA"]
            assert _bits(got) == _bits(want), (e, s)


# -- random rule bases -----------------------------------------------------------------------

_KNOTS = (-1.0, -0.5, -0.2, 0.0, 0.0, 0.1, 0.3, 0.3, 0.5, 1.0)


def _term(rng: np.random.Generator, name: str, kinds: tuple[str, ...]) -> str:
    kind = kinds[int(rng.integers(len(kinds)))]
    n = {"Triangle": 3, "Trapezoid": 4, "Ramp": 2, "Rectangle": 2}[kind]
    pts = sorted(float(rng.choice(_KNOTS)) + float(rng.choice([0.0, 0.0, 1e-7, 0.05]))
                 for _ in range(n))
    if kind == "Ramp" and rng.random() < 0.5:
        pts = pts[::-1]  # falling ramp
    if kind in ("Triangle", "Trapezoid") and rng.random() < 0.1:
        pts[0] = -math.inf
    if kind == "Trapezoid" and rng.random() < 0.1:
        pts[-1] = math.inf
    height = ""
    r = rng.random()
    if r < 0.15:
        height = " 0.5"
    elif r < 0.2:
        height = " 2.0"
    elif r < 0.22:
        height = " -0.5"
    return f"  term: {name} {kind} {' '.join(repr(p) for p in pts)}{height}"


def _antecedent(rng: np.random.Generator, inputs: dict[str, list[str]], depth: int) -> str:
    if depth == 0 or rng.random() < 0.4:
        var = str(rng.choice(list(inputs)))
        hedges = " ".join(str(rng.choice(["not", "very", "somewhat"]))
                          for _ in range(int(rng.choice([0, 0, 1, 2]))))
        term = str(rng.choice(inputs[var]))
        return f"{var} is {hedges + ' ' if hedges else ''}{term}"
    op = "and" if rng.random() < 0.5 else "or"
    left = _antecedent(rng, inputs, depth - 1)
    right = _antecedent(rng, inputs, depth - 1)
    text = f"{left} {op} {right}"
    return f"({text})" if rng.random() < 0.5 else text


def random_fll(seed: int, input_names: tuple[str, ...] | None = None,
               kinds: tuple[str, ...] = ("Triangle", "Trapezoid", "Ramp", "Rectangle")) -> str:
    """A random valid FLL engine (see the module docstring for what it covers)."""
    rng = np.random.default_rng(seed)
    names = input_names or tuple(f"in{i}" for i in range(int(rng.integers(1, 4))))
    lines = ["Engine: random"]
    inputs: dict[str, list[str]] = {}
    for name in names:
        terms = [f"t{j}" for j in range(int(rng.integers(1, 5)))]
        inputs[name] = terms
        lo = float(rng.choice([-1.0, -0.5, 0.0]))
        lines += [f"InputVariable: {name}",
                  f"  enabled: {'false' if rng.random() < 0.08 else 'true'}",
                  f"  range: {lo} {lo + float(rng.choice([0.5, 1.0, 2.0]))}",
                  f"  lock-range: {'true' if rng.random() < 0.3 else 'false'}"]
        lines += [_term(rng, t, kinds) for t in terms]
    outputs: dict[str, list[str]] = {}
    for k in range(int(rng.choice([1, 1, 2]))):
        name = f"out{k}"
        terms = [f"o{j}" for j in range(int(rng.integers(1, 4)))]
        outputs[name] = terms
        defuzz = str(rng.choice(["LargestOfMaximum", "SmallestOfMaximum", "MeanOfMaximum",
                                 "Centroid"]))
        res = int(rng.choice([1, 2, 7, 50, 100, 200, 201]))
        default = str(rng.choice(["nan", "0.0", "0.25", "-2.0"]))
        lines += [f"OutputVariable: {name}",
                  f"  enabled: {'false' if rng.random() < 0.08 else 'true'}",
                  f"  range: {float(rng.choice([-1.0, -0.5, 0.0]))} 1.0",
                  f"  lock-range: {'true' if rng.random() < 0.3 else 'false'}",
                  "  aggregation: Maximum", f"  defuzzifier: {defuzz} {res}",
                  f"  default: {default}",
                  f"  lock-previous: {'true' if rng.random() < 0.3 else 'false'}"]
        lines += [_term(rng, t, kinds) for t in terms]
    for b in range(int(rng.choice([1, 1, 2]))):
        act = "General"
        if rng.random() < 0.4:
            act = f"First {int(rng.integers(1, 3))} {float(rng.choice([0.0, 0.2, 0.5]))}"
        lines += [f"RuleBlock: b{b}",
                  f"  enabled: {'false' if rng.random() < 0.1 else 'true'}",
                  "  conjunction: Minimum", "  disjunction: Maximum", "  implication: Minimum",
                  f"  activation: {act}"]
        for _ in range(int(rng.integers(1, 6))):
            concl = []
            for _ in range(int(rng.choice([1, 1, 2]))):
                out = str(rng.choice(list(outputs)))
                hedge = str(rng.choice(["", "", "", "not ", "very ", "somewhat "]))
                concl.append(f"{out} is {hedge}{rng.choice(outputs[out])}")
            weight = f" with {float(rng.choice([0.5, 1.5, 0.0]))}" if rng.random() < 0.2 else ""
            lines.append(f"  rule: if {_antecedent(rng, inputs, 3)} then "
                         f"{' and '.join(concl)}{weight}")
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("kind", ["Triangle", "Trapezoid", "Ramp", "Rectangle", None])
def test_random_rule_bases_bit_identical(kind: str | None) -> None:
    kinds = (kind,) if kind else ("Triangle", "Trapezoid", "Ramp", "Rectangle")
    raised = 0
    for seed in range(60):
        raised += _compare(random_fll(1000 * len(kinds) + seed, kinds=kinds), 150, seed)
    assert raised < 60 * 150  # most evaluations are ordinary ones


def test_random_rule_bases_cover_the_features() -> None:
    """The generator does produce every feature the comparison is meant to cover."""
    specs = [parse_fll(random_fll(s)) for s in range(200)]
    outs = [o for sp in specs for o in sp.outputs.values()]
    blocks = [b for sp in specs for b in sp.rule_blocks]
    assert {o.defuzzifier for o in outs} == {"LargestOfMaximum", "SmallestOfMaximum",
                                             "MeanOfMaximum", "Centroid"}
    assert any(o.lock_previous for o in outs) and any(o.lock_range for o in outs)
    assert any(not o.enabled for o in outs)
    assert {b.activation for b in blocks} == {"General", "First"}
    texts = " ".join(r.text for b in blocks for r in b.rules)
    for word in (" not ", " very ", " somewhat ", " and ", " or ", " with "):
        assert word in texts
    kinds = {t.kind for sp in specs for v in sp.inputs.values() for t in v.terms.values()}
    assert kinds == {"Triangle", "Trapezoid", "Ramp", "Rectangle"}


# -- the replay loop -------------------------------------------------------------------------

def _python_switch_times(inputs: ReplayInputs, config: EmicsConfig | ThresholdConfig
                         ) -> list[float]:
    """The Python loop ``switch_times`` was before it was compiled (with the plain engine)."""
    t, ev, cv, ga = inputs.at_rate(config.rate_hz)
    e_arr = np.abs(ev - cv)
    if config.error_clamp is not None:
        e_arr = np.minimum(e_arr, config.error_clamp)
    gated = (~ga if config.gate_on_goal else np.zeros(len(t), dtype=bool)).tolist()
    es, cmds, ts = e_arr.tolist(), cv.tolist(), t.tolist()
    threshold = isinstance(config, ThresholdConfig)
    thr = config.threshold if isinstance(config, ThresholdConfig) else 0.0
    engine = None if threshold else FuzzyEngine.from_fll(
        getattr(config, "fll_path", None) or SHIPPED_FLL)
    alpha = config.effective_alpha
    one_minus = 1.0 - alpha
    warm_n, lock_n = config.effective_warmup_ticks, config.lockout_ticks
    ema = warm_sum = 0.0
    warm_count = lock_left = 0
    restart = False
    out: list[float] = []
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
            ema = warm_sum = 0.0
            warm_count = 0
        e = es[i]
        if warm_count < warm_n:
            warm_sum += e
            warm_count += 1
            ema = warm_sum / warm_n
            continue
        ema = alpha * e + one_minus * ema
        if ema > thr if engine is None else engine.evaluate(error=ema, speed=cmds[i]) > 0.0:
            out.append(float(ts[i]))
            lock_left = lock_n
            if lock_n == 0:
                ema = warm_sum = 0.0
                warm_count = 0
    return out


def _inputs(seed: int, n: int = 3000) -> ReplayInputs:
    """Logged-like inputs at 20 Hz (navigation 10 Hz): piecewise-constant commands with
    noise, an expert near them, speeds on the speed terms' vertices, a goal that comes and
    goes."""
    rng = np.random.default_rng(seed)
    seg = n // 40 + 1
    cmd = np.repeat(rng.choice([0.0, 0.02, -0.02, 0.03, -0.03, 0.2, 0.4, -0.1], 40), seg)[:n]
    cmd = cmd + np.where(rng.random(n) < 0.3, rng.normal(0, 0.01, n), 0.0)
    cmd = np.where(rng.random(n) < 0.05, rng.choice([0.02, 0.030000001, -0.0200000005], n), cmd)
    expert = cmd + np.repeat(rng.uniform(-0.02, 0.15, 40), seg)[:n] * (rng.random(n) < 0.9)
    goal = np.repeat(rng.random(40) < 0.85, seg)[:n]
    t = np.round(np.arange(n) / 20.0, 9)
    return ReplayInputs(t, np.where(goal, expert, 0.0), cmd, goal, 20.0, 10.0)


def _configs(rng: np.random.Generator, fll: Path | None) -> list[EmicsConfig | ThresholdConfig]:
    out: list[EmicsConfig | ThresholdConfig] = []
    for _ in range(6):
        alpha = float(rng.choice([0.02, 0.06, 0.1, 0.5, 1.0]))
        warm = int(rng.choice([0, 1, 16]))
        lockout = float(rng.choice([0.0, 0.2, 2.0, 10.0]))
        rate = float(rng.choice([5.0, 10.0]))
        gate = bool(rng.random() < 0.7)
        clamp = [0.1, 0.05, None][int(rng.integers(3))]
        out.append(EmicsConfig(fll_path=fll, alpha=alpha, warmup_ticks=warm, lockout_s=lockout,
                               rate_hz=rate, gate_on_goal=gate, error_clamp=clamp))
        if fll is None:
            out.append(ThresholdConfig(threshold=float(rng.choice([0.03, 0.07])), alpha=alpha,
                                       warmup_ticks=warm, lockout_s=lockout, rate_hz=rate,
                                       gate_on_goal=gate, error_clamp=clamp))
    return out


@pytest.mark.parametrize("seed", range(4))
def test_switch_times_equal_python_loop_and_decisions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    inp = _inputs(seed)
    switched = 0
    for cfg in _configs(rng, None):
        want = _python_switch_times(inp, cfg)
        assert switch_times(inp, cfg) == want, cfg
        assert run_switcher(inp, cfg, keep_decisions=True).predicted_switch_times == want, cfg
        switched += len(want)
    assert switched > 0


def test_switch_times_random_rule_bases(tmp_path: Path) -> None:
    """Random engines with inputs ``error`` and ``speed`` (lock-previous state, First,
    hedges, every defuzzifier) through the whole loop."""
    switched = raised = 0
    for seed in range(40):
        fll = tmp_path / f"r{seed}.fll"
        fll.write_text(random_fll(seed, input_names=("speed", "error") if seed % 2 else
                                  ("error", "speed")))
        rng = np.random.default_rng(seed)
        inp = _inputs(seed, 1200)
        for cfg in _configs(rng, fll)[:3]:
            try:
                want = _python_switch_times(inp, cfg)
            except (ValueError, ZeroDivisionError) as exc:
                with pytest.raises(type(exc)):
                    switch_times(inp, cfg)
                raised += 1
                continue
            assert switch_times(inp, cfg) == want, (seed, cfg)
            assert run_switcher(inp, cfg, keep_decisions=True).predicted_switch_times == want
            switched += len(want)
    assert switched > 0


_TIES = """Engine: ties
InputVariable: a
  enabled: true
  range: 0.0 1.0
  lock-range: false
  term: up Ramp 0.0 1.0
  term: down Ramp 1.0 0.0
OutputVariable: y
  enabled: true
  range: 0.0 1.0
  lock-range: false
  aggregation: Maximum
  defuzzifier: {defuzz} 10
  default: nan
  lock-previous: false
  term: left Rectangle 0.1 0.3
  term: right Rectangle 0.6 0.8 {height}
  term: nothing Rectangle 2.0 3.0
RuleBlock: rules
  enabled: true
  conjunction: Minimum
  disjunction: Maximum
  implication: Minimum
  activation: General
  rule: if a is up then y is left
  rule: if a is down then y is right
  rule: if a is very up then y is nothing
"""


@pytest.mark.parametrize("height", ["1.0", "0.9999995", "0.999999", "0.9999985", "1.0000005"])
@pytest.mark.parametrize("defuzz", ["LargestOfMaximum", "SmallestOfMaximum", "MeanOfMaximum"])
def test_maxima_within_the_tolerance(height: str, defuzz: str) -> None:
    """Two plateaus whose heights differ by about 1e-6 (the largest-of-maximum shortcut must
    hand these to the full scan), a term outside the range (an all-zero contribution), and
    degrees around the crossing of the two ramps."""
    text = _TIES.format(defuzz=defuzz, height=height)
    py = FuzzyEngine.from_fll_text(text)
    cc = CompiledEngine(parse_fll(text))
    xs = [0.5 + k * 2.5e-7 for k in range(-12, 13)] + [0.0, 1.0, 0.25, 0.75, 1e-7]
    for x in xs:
        assert _bits(cc.evaluate(a=x)["y"]) == _bits(py.evaluate(a=x)), (height, x)
