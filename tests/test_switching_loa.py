"""LOA multiplexer and control-mode policies."""

from __future__ import annotations

import pytest

from ocu_server.geometry import Twist2D
from ocu_server.switching import (
    POLICIES,
    ControlMode,
    Emics,
    Initiator,
    Loa,
    LoaChange,
    LoaMux,
    Refusal,
    policy_for,
)

TELE = Twist2D(0.3, 0.2)
AUTO = Twist2D(0.25, -0.1)
ZERO = Twist2D(0.0, 0.0)


def test_loa_values_and_codes() -> None:
    assert [loa.value for loa in Loa] == ["stop", "teleoperation", "autonomy", "shared"]
    assert [loa.code for loa in Loa] == [0, 1, 2, 3]
    assert Loa.from_code(2) is Loa.AUTONOMY and Loa("stop") is Loa.STOP
    assert Loa.from_code(3) is Loa.SHARED  # shared control (issue 12)
    with pytest.raises(ValueError):
        Loa.from_code(4)
    assert [m.value for m in ControlMode] == ["teleop", "autonomy", "hi", "mi", "ri"]
    assert [i.value for i in Initiator] == ["operator", "emics", "system"]


def test_toggle() -> None:
    assert Loa.TELEOPERATION.toggled() is Loa.AUTONOMY
    assert Loa.AUTONOMY.toggled() is Loa.TELEOPERATION
    assert Loa.STOP.toggled() is Loa.TELEOPERATION


def test_policies() -> None:
    assert policy_for("teleop").operator_loas == {Loa.TELEOPERATION, Loa.STOP}
    assert policy_for("autonomy").operator_loas == {Loa.AUTONOMY, Loa.STOP}
    assert policy_for("hi").operator_loas == set(Loa) == policy_for("mi").operator_loas
    assert policy_for("ri").operator_loas == {Loa.STOP}
    assert {m for m, p in POLICIES.items() if p.switcher_enabled} == {ControlMode.MI,
                                                                      ControlMode.RI}
    assert all(Loa.STOP in p.operator_loas for p in POLICIES.values())
    assert LoaMux("autonomy").loa is Loa.AUTONOMY
    assert {LoaMux(m).loa for m in ("teleop", "hi", "mi", "ri")} == {Loa.TELEOPERATION}


@pytest.mark.parametrize(("mode", "loa", "ok"), [
    ("teleop", Loa.AUTONOMY, False), ("teleop", Loa.STOP, True),
    ("autonomy", Loa.TELEOPERATION, False), ("autonomy", Loa.STOP, True),
    ("hi", Loa.AUTONOMY, True), ("mi", Loa.AUTONOMY, True),
    ("ri", Loa.AUTONOMY, False), ("ri", Loa.STOP, True)])
def test_operator_requests(mode: str, loa: Loa, ok: bool) -> None:
    mux = LoaMux(mode)
    res = mux.request(loa, Initiator.OPERATOR, 1.5)
    if ok:
        assert isinstance(res, LoaChange) and mux.loa is loa
        assert res.initiator is Initiator.OPERATOR and res.t == 1.5 and res.new is loa
        assert res.error_ema is None
    else:
        assert isinstance(res, Refusal) and mux.loa is res.current
        assert f"mode {mode}" in res.reason and loa.value in res.reason
        assert mux.history == []


def test_same_loa_is_refused_with_reason() -> None:
    mux = LoaMux("hi")
    res = mux.request("teleoperation", "operator", 0.0)
    assert isinstance(res, Refusal) and res.reason == "already in teleoperation"


def test_switcher_toggle_only_in_mi_and_ri() -> None:
    for mode in ("teleop", "autonomy", "hi"):
        res = LoaMux(mode).switcher_toggle(3.0)
        assert isinstance(res, Refusal) and "switcher may not" in res.reason
    for mode in ("mi", "ri"):
        mux = LoaMux(mode, stop_latch=False)  # the 2017 toggle stop -> teleoperation
        a = mux.switcher_toggle(3.0)
        b = mux.switcher_toggle(16.4)
        assert isinstance(a, LoaChange) and (a.previous, a.new) == (Loa.TELEOPERATION,
                                                                   Loa.AUTONOMY)
        assert isinstance(b, LoaChange) and b.new is Loa.TELEOPERATION
        stop = mux.request(Loa.STOP, Initiator.OPERATOR, 20.0)
        assert isinstance(stop, LoaChange) and stop.new is Loa.STOP
        c = mux.switcher_toggle(25.0)
        assert isinstance(c, LoaChange) and (c.previous, c.new) == (Loa.STOP, Loa.TELEOPERATION)


def test_a_persons_stop_latches_until_a_person_leaves_it() -> None:
    for mode in ("mi", "ri"):
        mux = LoaMux(mode)
        assert isinstance(mux.switcher_toggle(3.0), LoaChange)  # teleoperation -> autonomy
        assert isinstance(mux.request(Loa.STOP, Initiator.OPERATOR, 5.0), LoaChange)
        assert mux.stop_latched
        for t in (8.0, 20.0, 60.0):
            res = mux.switcher_toggle(t)
            assert isinstance(res, Refusal) and "holds until a person" in res.reason
            assert mux.loa is Loa.STOP
        # a person leaves it: in ri the operator may resume the interrupted LOA only
        assert isinstance(mux.request(Loa.AUTONOMY, Initiator.OPERATOR, 61.0), LoaChange)
        assert not mux.stop_latched
        assert isinstance(mux.switcher_toggle(70.0), LoaChange)  # the switcher works again
    ri = LoaMux("ri", initial_loa=Loa.TELEOPERATION)
    ri.request(Loa.STOP, Initiator.OPERATOR, 1.0)
    assert isinstance(ri.request(Loa.AUTONOMY, Initiator.OPERATOR, 2.0), Refusal)
    # the experimenter (system, as a person) latches and releases too
    mi = LoaMux("mi")
    mi.request(Loa.STOP, Initiator.SYSTEM, 1.0, person=True)
    assert isinstance(mi.switcher_toggle(2.0), Refusal)
    assert isinstance(mi.request(Loa.TELEOPERATION, Initiator.SYSTEM, 3.0, person=True),
                      LoaChange)
    # trial logic (system, not a person) does not latch
    sysmux = LoaMux("mi")
    sysmux.request(Loa.STOP, Initiator.SYSTEM, 1.0)
    assert not sysmux.stop_latched


def test_system_bypasses_policy() -> None:
    mux = LoaMux("ri")
    assert isinstance(mux.request(Loa.AUTONOMY, Initiator.SYSTEM, 0.0), LoaChange)


def test_emics_change_carries_the_decision() -> None:
    em = Emics()
    d = None
    for _ in range(17):
        d = em.update(0.3, 0.2, True)
    assert d is not None and d.switch
    mux = LoaMux("mi")
    res = mux.switcher_toggle(3.4, d)
    assert isinstance(res, LoaChange)
    assert res.initiator is Initiator.EMICS
    assert res.error_ema == d.error_ema and res.speed == 0.2
    assert [t for t, _ in res.rule_activations][1].startswith("if error is large")
    assert res.reason == d.reason() and "moving forward" in res.reason
    assert res.decision is d and mux.history == [res]


def test_select_and_zeroing_on_every_change() -> None:
    mux = LoaMux("hi")
    assert mux.select(TELE, AUTO) == TELE
    mux.request(Loa.AUTONOMY, Initiator.OPERATOR, 1.0)
    assert mux.zero_pending
    assert mux.select(TELE, AUTO) == ZERO  # tick of the change: zero first
    assert not mux.zero_pending
    assert mux.select(TELE, AUTO) == AUTO
    mux.request(Loa.STOP, Initiator.OPERATOR, 2.0)
    assert mux.select(TELE, AUTO) == ZERO
    assert mux.select(TELE, AUTO) == ZERO  # stop stays zero
    mux.request(Loa.TELEOPERATION, Initiator.OPERATOR, 3.0)
    assert mux.select(TELE, AUTO) == ZERO
    assert mux.select(TELE, AUTO) == TELE
    # a refusal does not zero anything
    LoaMux("teleop").request(Loa.AUTONOMY, Initiator.OPERATOR, 4.0)
    assert not mux.zero_pending
