"""FOLLOWUPS.md's worked examples as unit tests: First-activation rule bases (CA, HierEMICS),
the availability filter, BOIR/AIRM, the NEMICS negotiation table, the registry."""

from __future__ import annotations

import typing

import numpy as np
import pytest

from ocu_server.intent.availability import (
    AvailabilityFilter,
    OperatorStateSample,
    OperatorStateTracker,
)
from ocu_server.intent.boir import Boir, BoirConfig, MaxPosteriorSmoother, likelihood
from ocu_server.switching import Loa
from ocu_server.switching.switchers import (
    REGISTRY,
    SWITCHER_NAMES,
    CaSwitcher,
    HierSwitcher,
    Negotiation,
    Switcher,
    SwitcherInput,
    build_switcher,
    switcher_spec,
)
from ocu_server.trial.config import SwitcherKind, TrialConfig


def _rule(sw: CaSwitcher | HierSwitcher, **vals: float) -> tuple[int | None, float]:
    ev = sw.engine.evaluate_detailed(**vals)
    rule = next((i + 1 for i, f in enumerate(ev.triggered) if f), None)
    return rule, ev.output


@pytest.mark.parametrize(("loa", "ca", "e", "v", "rule", "switch"), [
    (1, 25, 0.02, 0.2, 1, True),     # (a) unavailable in teleop -> robot takes over
    (2, 25, 0.09, 0.2, 2, False),    # (b) unavailable in autonomy -> hold
    (1, 10, 0.075, 0.2, 3, False),   # (c) EMICS would switch, CA does not
    (1, 10, 0.085, 0.1, 4, True),    # (d) very large error
])
def test_ca_worked_cases(loa: int, ca: float, e: float, v: float, rule: int,
                         switch: bool) -> None:
    got_rule, out = _rule(CaSwitcher(), error=e, speed=v, current_loa=loa,
                          cognitive_availability=ca)
    assert got_rule == rule
    assert (out > 0) is switch


def test_ca_filter_crosses_18_deg_after_24_frames() -> None:
    f = AvailabilityFilter(warmup=25, ema=0.03)
    for _ in range(25):
        f.update(0.0)
    n = 0
    while f.value <= 18.0:
        f.update(35.0)
        n += 1
    assert n == 24  # 35 (1 - 0.97^n) > 18 first at n = 24


def test_availability_filter_warmup_is_cumulative_mean() -> None:
    f = AvailabilityFilter(warmup=25, ema=0.03)
    assert [f.update(x) for x in (10.0, 20.0, 30.0)] == [10.0, 15.0, 20.0]


def test_tracker_browser_sample_idle_grows_with_time() -> None:
    tr = OperatorStateTracker()
    tr.receive(0.0, OperatorStateSample(focus="ocu", visible=True, idle_s=10.0))
    tr.update(1.0, task_open=False)
    assert tr.raw_deg == 0.0
    tr.update(5.0, task_open=False)   # 10 + 5 s without input >= 15 s
    assert tr.raw_deg == tr.config.away_deg
    tr.receive(6.0, OperatorStateSample(focus="task"))
    tr.update(6.0, task_open=False)
    assert tr.raw_deg == tr.config.away_deg and tr.focus == "task"
    with pytest.raises(ValueError):
        tr.receive(7.0, OperatorStateSample(idle_s=float("nan")))


def test_tracker_headless_fallback_follows_the_task_prompt() -> None:
    tr = OperatorStateTracker()
    tr.update(0.0, task_open=True)
    assert tr.focus == "task" and tr.raw_deg == 35.0 and tr.source == "simulated"


HIER_TABLE = [
    (0.02, 0.2, 1, 25, 0.8, 2, 0.995),
    (0.02, 0.0, 1, 25, 0.8, 4, -0.995),
    (0.05, 0.0, 1, 20, 0.5, 3, 0.995),
    (0.09, 0.2, 1, 10, 0.55, 4, -0.505),
    (0.09, 0.2, 1, 10, 0.3, 6, 0.995),
    (0.075, 0.2, 1, 10, 0.3, 5, -0.335),
    (0.09, -0.025, 1, 10, 0.3, 6, 0.995),
    (0.09, -0.1, 1, 10, 0.3, 7, -0.995),
    (0.09, 0.2, 2, 25, 0.3, 1, -0.995),
    (0.09, 0.2, 2, 10, 0.8, 6, 0.995),
]


@pytest.mark.parametrize(("e", "v", "loa", "ca", "m", "rule", "out"), HIER_TABLE)
def test_hier_worked_table(e: float, v: float, loa: int, ca: float, m: float, rule: int,
                           out: float) -> None:
    got_rule, got = _rule(HierSwitcher(), error=e, speed=v, current_loa=loa,
                          cognitive_availability=ca, boir=m)
    assert got_rule == rule
    assert got == pytest.approx(out, abs=1e-9)


def test_hier_switcher_decision_explains_rule() -> None:
    sw = HierSwitcher()
    inp = SwitcherInput(0.0, expert_v=0.3, cmd_v=0.2, goal_active=True, loa=Loa.TELEOPERATION,
                        availability_deg=25.0, intent_max=0.8)
    decisions = [sw.step(inp) for _ in range(17)]
    d = decisions[-1]
    assert d.switch and d.rule == 2 and "takes over" in d.reason()
    assert d.extra["cognitive_availability"] == 25.0 and d.kind == "hier"
    assert all(not x.switch for x in decisions[:16])  # EMICS's 16-tick warm-up


def test_hier_goal_gating_and_bug_option() -> None:
    from ocu_server.switching.switchers import HierConfig

    inp = SwitcherInput(0.0, expert_v=0.0, cmd_v=0.2, goal_active=False, loa=Loa.TELEOPERATION,
                        availability_deg=25.0)
    gated = HierSwitcher()
    assert not any(gated.step(inp).switch for _ in range(40))
    buggy = HierSwitcher(HierConfig(gate_on_goal=False))  # the original's always-on bug
    assert any(buggy.step(inp).switch for _ in range(40))


def test_boir_worked_examples() -> None:
    cfg = BoirConfig()
    lik = likelihood(np.array([0.0, 90.0, 180.0]), np.array([5.0, 5.0, 5.0]), cfg)
    np.testing.assert_allclose(lik, [0.60653, 0.26360, 0.11456], atol=5e-6)
    b = Boir(3, cfg)
    steps = [b.step(lik).copy() for _ in range(3)]
    np.testing.assert_allclose(steps[0], [0.61596, 0.26770, 0.11634], atol=5e-6)
    np.testing.assert_allclose(steps[1], [0.76944, 0.18092, 0.04964], atol=5e-6)
    np.testing.assert_allclose(steps[2], [0.83745, 0.12917, 0.03338], atol=5e-6)
    lik2 = likelihood(np.array([30.0, 30.0, 30.0]), np.array([5.0, 10.0, 20.0]), cfg)
    np.testing.assert_allclose(Boir(3, cfg).step(lik2), [0.54655, 0.33150, 0.12195], atol=5e-6)
    a = Boir(3, cfg)
    a.click(1)
    airm = [a.step(lik).copy() for _ in range(11)]
    np.testing.assert_allclose(airm[0], [0.00920, 0.98906, 0.00174], atol=5e-6)
    np.testing.assert_allclose(airm[5], [0.11258, 0.87250, 0.01492], atol=5e-6)
    np.testing.assert_allclose(airm[9], [0.50019, 0.46695, 0.03286], atol=5e-6)
    np.testing.assert_allclose(airm[10], [0.68318, 0.28156, 0.03526], atol=5e-6)
    assert a.airm_active is None


def test_max_posterior_smoother() -> None:
    s = MaxPosteriorSmoother(0.15, 5)
    assert [s.update(x) for x in [0.4] * 5 + [1.0]] == [None] * 5 + [0.49]


def _negotiate(delta: float | None, events: dict[float, tuple[str, int]],
               current: int = 1, until: float = 8.0) -> tuple[int, float] | None:
    """Run the state machine on 0.2 s ticks; events: t -> (who, loa)."""
    neg = Negotiation(6.0, 0.2, 0.2)
    neg.tick(-0.2, current, delta)  # a utility message has enabled it
    for k in range(round(until / 0.2) + 1):
        t = round(k * 0.2, 9)
        if t in events:
            who, loa = events[t]
            (neg.suggest_human if who == "h" else neg.suggest_ai)(loa)
        ag = neg.tick(t, current, delta)
        if ag is not None:
            return ag.loa, t
    return None


@pytest.mark.parametrize(("delta", "events", "expected"), [
    (0.5, {0.0: ("a", 2)}, (2, 6.2)),
    (0.5, {0.0: ("a", 2), 2.0: ("h", 1)}, (1, 5.4)),
    (0.5, {0.0: ("a", 2), 1.0: ("h", 2)}, (2, 1.0)),
    (0.2, {0.0: ("h", 2)}, (2, 4.4)),
    (0.2, {0.0: ("h", 2), 2.0: ("h", 1)}, (1, 2.0)),
    (0.9, {0.0: ("h", 2)}, (2, 6.0)),
    (1.0, {0.0: ("h", 2)}, (2, 6.2)),
])
def test_nemics_negotiation_table(delta: float, events: dict[float, tuple[str, int]],
                                  expected: tuple[int, float]) -> None:
    assert _negotiate(delta, events) == expected


def test_nemics_disabled_without_delta_loses_presses() -> None:
    neg = Negotiation()
    neg.suggest_human(2)
    assert all(neg.tick(k * 0.2, 1, None) is None for k in range(50))
    assert neg.phase == "disabled"


@pytest.mark.parametrize(("delta", "t"), [(0.1, 3.79), (0.2, 4.35), (0.5, 5.22), (0.9, 5.87)])
def test_nemics_concession_times(delta: float, t: float) -> None:
    assert Negotiation().concession_s(delta) == pytest.approx(t, abs=0.005)


def test_registry_matches_config_literal() -> None:
    assert set(typing.get_args(SwitcherKind)) == set(SWITCHER_NAMES)
    cfg = TrialConfig()
    for name, spec in REGISTRY.items():
        sw = build_switcher(name, getattr(cfg, spec.config_field))
        assert isinstance(sw, Switcher)
        assert sw.kind == ("emics" if name == "fuzzy" else name)
    with pytest.raises(ValueError, match="choose one of"):
        switcher_spec("bogus")
