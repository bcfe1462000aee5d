"""Parser for the FuzzyLite Language (FLL, fuzzylite 6) subset used by the switcher.

Supported: sections ``Engine``, ``InputVariable``, ``OutputVariable``, ``RuleBlock``; keys
``description``, ``enabled``, ``range``, ``lock-range``, ``term`` (Triangle, Trapezoid, Ramp,
Rectangle), ``aggregation``, ``defuzzifier`` (LargestOfMaximum, SmallestOfMaximum,
MeanOfMaximum, Centroid; optional resolution, default 100 as in fuzzylite), ``default``,
``lock-previous``, ``conjunction``, ``disjunction``, ``implication``, ``activation``
(``General``, or ``First [rules [threshold]]`` as fuzzylite's ``First``: only the first
``rules`` rules, in order, whose degree is > 0 and >= ``threshold`` are triggered), ``rule``.
Norms: Minimum / Maximum (or ``none``). ``#`` starts a comment.
Rules: ``if <antecedent> then <var> is [hedge ...] <term> [and ...] [with <weight>]``; the
antecedent has propositions ``<var> is [hedge ...] <term>`` joined by ``and`` / ``or`` with
parentheses; ``and`` binds tighter than ``or`` (as fuzzylite's function precedence), both
left-associative. Hedges (fuzzylite's): ``not`` (1 - mu), ``very`` (mu^2), ``somewhat``
(sqrt mu); as in fuzzylite they apply right to left (the one next to the term first), so
``not very large`` = 1 - large^2. Every error raises :class:`FllError` with the 1-based line number.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ocu_server.switching.fuzzy_terms import Term, make_term

NORMS_T = ("Minimum",)
NORMS_S = ("Maximum",)
DEFUZZIFIERS = ("LargestOfMaximum", "SmallestOfMaximum", "MeanOfMaximum", "Centroid")
DEFAULT_RESOLUTION = 100  # fuzzylite's IntegralDefuzzifier default


class FllError(ValueError):
    """An error in an FLL text; ``str()`` is ``line N: reason``."""

    def __init__(self, line: int, reason: str) -> None:
        super().__init__(f"line {line}: {reason}")
        self.line = line
        self.reason = reason


@dataclass
class Variable:
    """Common part of input and output variables (range in the variable's unit)."""

    name: str
    line: int
    enabled: bool = True
    minimum: float = -math.inf
    maximum: float = math.inf
    lock_range: bool = False
    terms: dict[str, Term] = field(default_factory=dict)

    def bound(self, value: float) -> float:
        """Apply ``lock-range`` (clip to [minimum, maximum]) like fuzzylite's setValue."""
        if self.lock_range and not math.isnan(value):
            return min(max(value, self.minimum), self.maximum)
        return value


@dataclass
class InputVariable(Variable):
    pass


@dataclass
class OutputVariable(Variable):
    aggregation: str | None = None
    defuzzifier: str | None = None
    resolution: int = DEFAULT_RESOLUTION
    default: float = math.nan
    lock_previous: bool = False


#: Supported hedges (fuzzylite ``Not``, ``Very``, ``Somewhat``).
HEDGES = ("not", "very", "somewhat")


@dataclass(frozen=True)
class Proposition:
    """``variable is [hedge ...] term``; ``hedges`` in text order (applied right to left)."""

    variable: str
    term: str
    hedges: tuple[str, ...] = ()

    @property
    def nots(self) -> int:
        """Number of ``not`` hedges."""
        return sum(1 for h in self.hedges if h == "not")


@dataclass(frozen=True)
class Operator:
    """Binary ``and`` / ``or`` node."""

    op: str
    left: Expression
    right: Expression


Expression = Proposition | Operator


@dataclass(frozen=True)
class Rule:
    text: str
    line: int
    antecedent: Expression
    conclusions: tuple[Proposition, ...]
    weight: float = 1.0


@dataclass
class RuleBlock:
    name: str
    line: int
    enabled: bool = True
    conjunction: str | None = None
    disjunction: str | None = None
    implication: str | None = None
    activation: str = "General"
    #: ``First`` activation: at most this many rules are triggered ...
    first_rules: int = 1
    #: ... each with degree >= this threshold (and > 0 within 1e-6)
    first_threshold: float = 0.0
    rules: list[Rule] = field(default_factory=list)


@dataclass
class EngineSpec:
    """A parsed FLL engine."""

    name: str = ""
    inputs: dict[str, InputVariable] = field(default_factory=dict)
    outputs: dict[str, OutputVariable] = field(default_factory=dict)
    rule_blocks: list[RuleBlock] = field(default_factory=list)


_SECTIONS = ("Engine", "InputVariable", "OutputVariable", "RuleBlock")
_KEYS: dict[str, tuple[str, ...]] = {
    "Engine": ("description",),
    "InputVariable": ("description", "enabled", "range", "lock-range", "term"),
    "OutputVariable": ("description", "enabled", "range", "lock-range", "term", "aggregation",
                       "defuzzifier", "default", "lock-previous"),
    "RuleBlock": ("description", "enabled", "conjunction", "disjunction", "implication",
                  "activation", "rule"),
}
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_.]*$")


def _scalar(text: str, line: int, what: str) -> float:
    t = text.strip().lower()
    special = {"nan": math.nan, "inf": math.inf, "+inf": math.inf, "-inf": -math.inf}
    if t in special:
        return special[t]
    try:
        return float(text)
    except ValueError:
        raise FllError(line, f"{what}: expected a number, got {text!r}") from None


def _boolean(text: str, line: int, key: str) -> bool:
    if text == "true":
        return True
    if text == "false":
        return False
    raise FllError(line, f"{key}: expected true or false, got {text!r}")


def _name(text: str, line: int, what: str) -> str:
    if not _NAME_RE.match(text):
        raise FllError(line, f"invalid {what} name {text!r}")
    return text


def parse_fll(text: str) -> EngineSpec:
    """Parse FLL text into an :class:`EngineSpec`; raises :class:`FllError`."""
    spec = EngineSpec()
    section: str | None = None
    current: InputVariable | OutputVariable | RuleBlock | None = None
    pending_rules: list[tuple[int, str, RuleBlock]] = []
    seen_engine = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        if ":" not in line:
            raise FllError(lineno, f"expected 'key: value', got {line!r}")
        key, value = (s.strip() for s in line.split(":", 1))
        if key in _SECTIONS:
            section = key
            if key == "Engine":
                if seen_engine or spec.inputs or spec.outputs or spec.rule_blocks:
                    raise FllError(lineno, "Engine: must appear once, before any other section")
                seen_engine = True
                spec.name = value
                current = None
            elif key == "InputVariable":
                name = _name(value, lineno, "input variable")
                if name in spec.inputs or name in spec.outputs:
                    raise FllError(lineno, f"duplicate variable {name!r}")
                current = spec.inputs[name] = InputVariable(name, lineno)
            elif key == "OutputVariable":
                name = _name(value, lineno, "output variable")
                if name in spec.inputs or name in spec.outputs:
                    raise FllError(lineno, f"duplicate variable {name!r}")
                current = spec.outputs[name] = OutputVariable(name, lineno)
            else:
                current = RuleBlock(value, lineno)
                spec.rule_blocks.append(current)
            continue
        if section is None:
            raise FllError(lineno, f"key {key!r} outside any section")
        if key not in _KEYS[section]:
            raise FllError(lineno, f"unknown key {key!r} in {section} (allowed: "
                                   f"{', '.join(_KEYS[section])})")
        if key == "description":
            continue
        if isinstance(current, RuleBlock):
            _rule_block_key(current, key, value, lineno, pending_rules)
        elif current is not None:
            _variable_key(current, key, value, lineno)
    for var in [*spec.inputs.values(), *spec.outputs.values()]:
        if not var.terms:
            raise FllError(var.line, f"variable {var.name!r} has no terms")
        if var.minimum > var.maximum:
            raise FllError(var.line, f"variable {var.name!r}: range minimum > maximum")
    for out in spec.outputs.values():
        if out.defuzzifier is None:
            raise FllError(out.line, f"output variable {out.name!r} needs a defuzzifier")
        if out.aggregation is None:
            raise FllError(out.line, f"output variable {out.name!r} needs an aggregation")
        if not (math.isfinite(out.minimum) and math.isfinite(out.maximum)):
            raise FllError(out.line, f"output variable {out.name!r} needs a finite range")
    for lineno, rtext, block in pending_rules:
        block.rules.append(parse_rule(rtext, lineno, spec, block))
    return spec


def _variable_key(var: InputVariable | OutputVariable, key: str, value: str, line: int) -> None:
    if key == "enabled":
        var.enabled = _boolean(value, line, key)
    elif key == "range":
        parts = value.split()
        if len(parts) != 2:
            raise FllError(line, f"range: expected 'minimum maximum', got {value!r}")
        var.minimum, var.maximum = (_scalar(p, line, "range") for p in parts)
    elif key == "lock-range":
        var.lock_range = _boolean(value, line, key)
    elif key == "term":
        parts = value.split()
        if len(parts) < 2:
            raise FllError(line, f"term: expected 'name Class parameters...', got {value!r}")
        tname = _name(parts[0], line, "term")
        if tname in var.terms:
            raise FllError(line, f"duplicate term {tname!r} in variable {var.name!r}")
        params = [_scalar(p, line, f"term {tname}") for p in parts[2:]]
        try:
            var.terms[tname] = make_term(parts[1], tname, params)
        except ValueError as exc:
            raise FllError(line, str(exc)) from None
    elif isinstance(var, OutputVariable):
        if key == "aggregation":
            if value not in NORMS_S:
                raise FllError(line, f"aggregation: unsupported {value!r} (supported: Maximum)")
            var.aggregation = value
        elif key == "defuzzifier":
            parts = value.split()
            if not parts or parts[0] not in DEFUZZIFIERS:
                raise FllError(line, f"defuzzifier: unsupported {value!r} (supported: "
                                     f"{', '.join(DEFUZZIFIERS)})")
            var.defuzzifier = parts[0]
            if len(parts) > 2:
                raise FllError(line, f"defuzzifier: expected 'Name [resolution]', got {value!r}")
            if len(parts) == 2:
                if not parts[1].isdigit() or int(parts[1]) < 1:
                    raise FllError(line, f"defuzzifier: resolution must be a positive integer, "
                                         f"got {parts[1]!r}")
                var.resolution = int(parts[1])
        elif key == "default":
            var.default = _scalar(value, line, key)
        elif key == "lock-previous":
            var.lock_previous = _boolean(value, line, key)


def _rule_block_key(block: RuleBlock, key: str, value: str, line: int,
                    pending: list[tuple[int, str, RuleBlock]]) -> None:
    if key == "enabled":
        block.enabled = _boolean(value, line, key)
    elif key in ("conjunction", "implication"):
        if value in ("none", ""):
            setattr(block, key, None)
        elif value in NORMS_T:
            setattr(block, key, value)
        else:
            raise FllError(line, f"{key}: unsupported {value!r} (supported: Minimum, none)")
    elif key == "disjunction":
        if value in ("none", ""):
            block.disjunction = None
        elif value in NORMS_S:
            block.disjunction = value
        else:
            raise FllError(line, f"disjunction: unsupported {value!r} (supported: Maximum, none)")
    elif key == "activation":
        parts = value.split()
        if not parts or parts[0] in ("General", "none"):
            if len(parts) > 1:
                raise FllError(line, f"activation: General takes no parameters, got {value!r}")
            block.activation = "General"
        elif parts[0] == "First":
            if len(parts) > 3:
                raise FllError(line, f"activation: expected 'First [rules [threshold]]', "
                                     f"got {value!r}")
            if len(parts) >= 2:
                if not parts[1].isdigit() or int(parts[1]) < 1:
                    raise FllError(line, f"activation: First rules must be a positive integer, "
                                         f"got {parts[1]!r}")
                block.first_rules = int(parts[1])
            if len(parts) == 3:
                thr = _scalar(parts[2], line, "activation threshold")
                if not math.isfinite(thr):
                    raise FllError(line, f"activation: First threshold must be finite, "
                                         f"got {parts[2]!r}")
                block.first_threshold = thr
            block.activation = "First"
        else:
            raise FllError(line, f"activation: unsupported {value!r} (supported: General, First)")
    elif key == "rule":
        pending.append((line, value, block))


_TOKEN_RE = re.compile(r"\(|\)|[^\s()]+")


def parse_rule(text: str, line: int, spec: EngineSpec, block: RuleBlock) -> Rule:
    """Parse one rule text; variables and terms are checked against ``spec``."""
    tokens = _TOKEN_RE.findall(text)
    if not tokens or tokens[0] != "if":
        raise FllError(line, "rule must start with 'if'")
    if "then" not in tokens:
        raise FllError(line, "rule has no 'then'")
    ti = tokens.index("then")
    ante_tokens = tokens[1:ti]
    cons_tokens = tokens[ti + 1:]
    weight = 1.0
    if "with" in cons_tokens:
        wi = cons_tokens.index("with")
        if wi != len(cons_tokens) - 2:
            raise FllError(line, "'with' must be followed by exactly one weight")
        weight = _scalar(cons_tokens[-1], line, "rule weight")
        cons_tokens = cons_tokens[:wi]
    if not ante_tokens:
        raise FllError(line, "empty antecedent")
    parser = _AntecedentParser(ante_tokens, line, spec)
    antecedent = parser.parse()
    if parser.uses("and") and block.conjunction is None:
        raise FllError(line, "rule uses 'and' but the rule block has no conjunction")
    if parser.uses("or") and block.disjunction is None:
        raise FllError(line, "rule uses 'or' but the rule block has no disjunction")
    conclusions: list[Proposition] = []
    i = 0
    while True:
        prop, i = _proposition(cons_tokens, i, line, spec, output=True)
        conclusions.append(prop)
        if i == len(cons_tokens):
            break
        if cons_tokens[i] != "and":
            raise FllError(line, f"consequent: expected 'and' or end, got {cons_tokens[i]!r}")
        i += 1
    if block.implication is None:
        raise FllError(line, "rule block has no implication operator")
    return Rule(text, line, antecedent, tuple(conclusions), weight)


def _proposition(tokens: list[str], i: int, line: int, spec: EngineSpec,
                 output: bool) -> tuple[Proposition, int]:
    where = "consequent" if output else "antecedent"
    if i >= len(tokens):
        raise FllError(line, f"{where}: expected a variable, got end of rule")
    var = tokens[i]
    variables: dict[str, InputVariable] | dict[str, OutputVariable]
    variables = spec.outputs if output else spec.inputs
    if var not in variables:
        kind = "output" if output else "input"
        raise FllError(line, f"{where}: unknown {kind} variable {var!r}")
    if i + 1 >= len(tokens) or tokens[i + 1] != "is":
        raise FllError(line, f"{where}: expected 'is' after {var!r}")
    j = i + 2
    hedges: list[str] = []
    while j < len(tokens) and tokens[j] in HEDGES:
        hedges.append(tokens[j])
        j += 1
    if j >= len(tokens):
        raise FllError(line, f"{where}: expected a term after '{var} is'")
    term = tokens[j]
    if term not in variables[var].terms:
        raise FllError(line, f"{where}: unknown term {term!r} of variable {var!r} "
                             f"(supported hedges: {', '.join(HEDGES)})")
    return Proposition(var, term, tuple(hedges)), j + 1


class _AntecedentParser:
    """Recursive-descent parser: or_expr := and_expr ('or' and_expr)*; and_expr := atom
    ('and' atom)*; atom := '(' or_expr ')' | proposition."""

    def __init__(self, tokens: list[str], line: int, spec: EngineSpec) -> None:
        self.tokens = tokens
        self.i = 0
        self.line = line
        self.spec = spec
        self.ops: set[str] = set()

    def uses(self, op: str) -> bool:
        return op in self.ops

    def parse(self) -> Expression:
        expr = self._or()
        if self.i != len(self.tokens):
            raise FllError(self.line, f"antecedent: unexpected {self.tokens[self.i]!r}")
        return expr

    def _or(self) -> Expression:
        left = self._and()
        while self.i < len(self.tokens) and self.tokens[self.i] == "or":
            self.i += 1
            self.ops.add("or")
            left = Operator("or", left, self._and())
        return left

    def _and(self) -> Expression:
        left = self._atom()
        while self.i < len(self.tokens) and self.tokens[self.i] == "and":
            self.i += 1
            self.ops.add("and")
            left = Operator("and", left, self._atom())
        return left

    def _atom(self) -> Expression:
        if self.i < len(self.tokens) and self.tokens[self.i] == "(":
            self.i += 1
            expr = self._or()
            if self.i >= len(self.tokens) or self.tokens[self.i] != ")":
                raise FllError(self.line, "antecedent: missing ')'")
            self.i += 1
            return expr
        if self.i < len(self.tokens) and self.tokens[self.i] == ")":
            raise FllError(self.line, "antecedent: unexpected ')'")
        prop, self.i = _proposition(self.tokens, self.i, self.line, self.spec, output=False)
        return prop
