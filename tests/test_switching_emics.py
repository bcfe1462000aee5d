"""EMICS and the threshold switcher: filter, warm-up, lockout, gating, rates, EMICS.md times."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from ocu_server.switching import (
    Emics,
    EmicsConfig,
    FuzzyEngine,
    SwitchDecision,
    ThresholdConfig,
    ThresholdSwitcher,
)
from ocu_server.switching.fuzzy import SHIPPED_FLL

E_TOLERANT = 0.002575 / 0.035 - 1e-6 / (1 / 0.02 + 1 / 0.015)


def settled(config: EmicsConfig | None = None) -> Emics:
    """An EMICS that warmed up on zero error (E = 0), decisions live."""
    em = Emics(config)
    for _ in range(em.config.effective_warmup_ticks):
        d = em.update(0.0, 0.0, True)
        assert d.warming_up and not d.switch
    assert em.error_ema == 0.0
    return em


def ticks_to_switch(em: Emics, e: float, limit: int = 400, cmd_v: float = 0.0) -> int | None:
    """Constant raw error ``e`` (expert asks e more than commanded); ticks until a switch."""
    for n in range(1, limit + 1):
        if em.update(cmd_v + e, cmd_v, True).switch:
            return n
    return None


@pytest.mark.parametrize(("e", "ticks"), [(0.1, 22), (0.09, 28), (0.08, 41), (0.075, 65)])
def test_time_to_switch_from_settled_zero(e: float, ticks: int) -> None:
    n = ticks_to_switch(settled(), e)
    assert n == ticks
    assert n * 0.2 == pytest.approx({22: 4.4, 28: 5.6, 41: 8.2, 65: 13.0}[ticks])
    # closed form of the EMA from 0: E_n = e (1 - 0.94^n); first n with E_n >= boundary
    closed = next(k for k in range(1, 500) if e * (1 - 0.94 ** k) >= E_TOLERANT)
    assert n == closed


@pytest.mark.parametrize("e", [0.073, 0.0735, 0.07])
def test_below_boundary_never_switches(e: float) -> None:
    em = settled()
    assert ticks_to_switch(em, e, limit=1500) is None
    assert em.error_ema == pytest.approx(e, abs=1e-9)  # settled at e, still below


def test_switch_while_moving_forward_has_same_timing() -> None:
    em = settled()
    # cmd 0.25, expert 0.35: |0.35 - 0.25| = 0.09999999999999998 (float), clamped no-op
    assert ticks_to_switch(em, 0.1, cmd_v=0.25) == 22


def test_warmup_ramp_and_tolerance_fire_on_tick_17() -> None:
    em = Emics()
    ds = [em.update(0.1, 0.0, True) for _ in range(17)]
    for k, d in enumerate(ds[:16], start=1):
        assert d.warming_up and not d.switch and d.warmup_tick == k
        assert math.isnan(d.output)
        assert d.error_ema == sum([0.1] * k) / 16
    assert ds[15].error_ema == 0.10000000000000002
    assert not ds[16].warming_up and ds[16].switch
    assert ds[16].error_ema == 0.10000000000000002
    assert ds[16].output == pytest.approx(0.995, abs=1e-12)
    assert ds[16].memberships["error"]["large"] == 1.0


def test_raw_error_is_clamped_and_absolute() -> None:
    em = Emics()
    d = em.update(0.0, 0.35, True)  # going faster than the expert also counts
    assert d.error == 0.1
    assert d.error_ema == 0.1 / 16
    d = em.update(0.3, 0.25, True)
    assert d.error == pytest.approx(0.05, abs=1e-15)


def test_lockout_then_fresh_warmup() -> None:
    em = Emics()
    ds = [em.update(0.1, 0.0, True) for _ in range(17 + 67)]
    switches = [k for k, d in enumerate(ds, start=1) if d.switch]
    assert switches == [17, 17 + 67]  # next switch 67 ticks = 13.4 s later
    assert pytest.approx(13.4) == 67 * 0.2
    locked = ds[17:17 + 50]
    assert all(d.locked and not d.switch for d in locked)
    assert [d.lockout_ticks_left for d in locked] == list(range(49, -1, -1))
    warm = ds[67:67 + 16]
    assert all(d.warming_up and not d.locked for d in warm)
    assert warm[0].error_ema == 0.1 / 16  # fresh warm-up from zero
    assert "lockout" in locked[0].reason()


def test_lockout_counts_time_even_without_goal() -> None:
    em = Emics()
    for _ in range(17):
        d = em.update(0.1, 0.0, True)
    assert d.switch
    for _ in range(50):
        d = em.update(0.0, 0.0, False)
        assert d.locked and d.gated
    d = em.update(0.1, 0.0, True)
    assert d.warming_up and d.warmup_tick == 1


def test_reversing_inhibits_switching() -> None:
    em = Emics()
    # saturated error while the operator reverses at -0.2 m/s: never fires
    for _ in range(300):
        d = em.update(-0.1, -0.2, True)
        assert not d.switch
    assert d.error_ema == pytest.approx(0.1, abs=1e-12)
    assert "reversing" in d.reason()
    d = em.update(0.1, 0.0, True)  # stops reversing: fires at once
    assert d.switch


def test_gating_freezes_state_and_does_not_count() -> None:
    em = Emics()
    for _ in range(10):
        em.update(0.1, 0.0, True)
    frozen = em.error_ema
    for _ in range(30):
        d = em.update(0.5, 0.0, False)
        assert d.gated and not d.switch and d.error_ema == frozen
        assert "no active goal" in d.reason()
    assert em.error_ema == frozen and em.ticks == 10
    ds = [em.update(0.1, 0.0, True) for _ in range(7)]
    assert [d.switch for d in ds] == [False] * 6 + [True]  # tick 17 of counted ticks


def test_gating_can_be_disabled() -> None:
    em = Emics(EmicsConfig(gate_on_goal=False))
    ds = [em.update(0.1, 0.0, False) for _ in range(17)]
    assert ds[-1].switch and not ds[-1].gated


@pytest.mark.parametrize("rate", [10.0, 20.0, 2.5])
def test_rate_change_keeps_time_constant(rate: float) -> None:
    cfg = EmicsConfig(rate_hz=rate)
    assert cfg.effective_alpha == pytest.approx(1 - 0.94 ** (5.0 / rate))
    assert cfg.effective_warmup_ticks == round(16 * rate / 5.0)
    assert cfg.lockout_ticks == round(10.0 * rate)
    n = ticks_to_switch(settled(cfg), 0.1, limit=2000)
    assert n is not None
    assert abs(n / rate - 4.4) <= 0.2 + 1e-9  # within one reference tick of 4.4 s


def test_reference_rate_uses_alpha_exactly() -> None:
    assert EmicsConfig().effective_alpha == 0.06
    assert EmicsConfig().effective_warmup_ticks == 16
    assert EmicsConfig().lockout_ticks == 50


def test_non_finite_inputs_raise_and_do_not_touch_state() -> None:
    em = Emics()
    for _ in range(5):
        em.update(0.05, 0.0, True)
    before = (em.error_ema, em.ticks)
    for bad in [(math.nan, 0.0), (0.0, math.inf), (-math.inf, 0.0)]:
        with pytest.raises(ValueError, match="non-finite"):
            em.update(bad[0], bad[1], True)
    assert (em.error_ema, em.ticks) == before
    th = ThresholdSwitcher()
    with pytest.raises(ValueError):
        th.update(math.nan, 0.0, True)


def test_operator_switch_is_a_no_op_and_reset_restarts() -> None:
    em = Emics()
    for _ in range(20):
        em.update(0.06, 0.0, True)
    state = (em.error_ema, em.ticks, em.locked)
    em.notify_operator_switch()
    assert (em.error_ema, em.ticks, em.locked) == state
    em.reset()
    assert (em.error_ema, em.ticks, em.locked) == (0.0, 0, False)
    assert em.update(0.1, 0.0, True).warming_up


def test_decision_is_frozen_and_explains_itself() -> None:
    em = settled()
    d = None
    for _ in range(22):
        d = em.update(0.3, 0.2, True)
    assert isinstance(d, SwitchDecision) and d.switch
    with pytest.raises(AttributeError):
        d.switch = False  # type: ignore[misc]
    assert d.reason().startswith("goal-directed motion error 0.074 m/s is large")
    assert "moving forward" in d.reason()
    assert len(d.rule_activations) == 3
    assert d.memberships["speed"]["forward"] == 1.0
    em2 = settled()
    d2 = em2.update(0.03, 0.0, True)
    assert not d2.switch and "small" in d2.reason() and "no change" in d2.reason()


def test_custom_fll_path_and_engine() -> None:
    em = Emics(EmicsConfig(fll_path=SHIPPED_FLL))
    assert em.engine.output_names == ["change_LOA"]
    bad = FuzzyEngine.from_fll_text(SHIPPED_FLL.read_text().replace("speed", "velocity"))
    with pytest.raises(ValueError, match="fll_path"):
        Emics(engine=bad)


@pytest.mark.parametrize(("field", "value"), [
    ("rate_hz", 0.0), ("rate_hz", -5.0), ("alpha", 0.0), ("alpha", 1.5), ("warmup_ticks", -1),
    ("lockout_s", -1.0), ("error_clamp", 0.0), ("reference_rate_hz", 0.0), ("bogus", 1)])
def test_config_validation_names_the_field(field: str, value: float) -> None:
    with pytest.raises(ValidationError) as info:
        EmicsConfig(**{field: value})
    assert field in str(info.value)


def test_config_defaults() -> None:
    c = EmicsConfig()
    assert (c.rate_hz, c.alpha, c.warmup_ticks, c.lockout_s, c.error_clamp, c.fll_path,
            c.gate_on_goal, c.reference_rate_hz) == (5.0, 0.06, 16, 10.0, 0.1, None, True, 5.0)
    assert EmicsConfig(alpha=1.0).alpha == 1.0
    t = ThresholdConfig()
    assert (t.alpha, t.warmup_ticks, t.threshold, t.lockout_s, t.rate_hz, t.error_clamp,
            t.gate_on_goal) == (0.06, 25, 0.07, 10.0, 5.0, None, False)
    with pytest.raises(ValidationError, match="threshold"):
        ThresholdConfig(threshold=-0.1)


def test_threshold_switcher_basics() -> None:
    th = ThresholdSwitcher()
    ds = [th.update(0.3, 0.0, False) for _ in range(26)]  # no clamp, no gating by default
    assert all(d.warming_up for d in ds[:25])
    assert ds[24].error_ema == pytest.approx(0.3, abs=1e-12)
    assert ds[25].switch and ds[25].error == pytest.approx(0.3)
    assert ds[25].output == pytest.approx(ds[25].error_ema - 0.07)
    assert "> threshold 0.070" in ds[25].reason()
    # switches strictly above 0.07: E settled at exactly 0.07 never fires
    th2 = ThresholdSwitcher(ThresholdConfig(warmup_ticks=1))
    assert not any(th2.update(0.07, 0.0, True).switch for _ in range(100))


def test_threshold_switches_more_than_fuzzy_on_the_same_noisy_input() -> None:
    rng = np.random.default_rng(2017)
    n = 3000  # 10 min at 5 Hz
    cmd = np.clip(0.25 + rng.normal(0.0, 0.05, n), -0.4, 0.4)
    err = np.abs(rng.normal(0.06, 0.035, n))
    expert = cmd + err * np.sign(rng.uniform(-1.0, 1.0, n))
    em, th = Emics(), ThresholdSwitcher()
    fuzzy = sum(em.update(float(x), float(c), True).switch for x, c in zip(expert, cmd,
                                                                           strict=True))
    thresh = sum(th.update(float(x), float(c), True).switch for x, c in zip(expert, cmd,
                                                                            strict=True))
    assert thresh > 5 * max(fuzzy, 1)
    assert (fuzzy, thresh) == (1, 18)
