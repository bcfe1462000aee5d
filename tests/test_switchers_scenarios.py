"""Every switcher plugin in a shipped arena (usar_office corridor, perfect localisation)."""

from __future__ import annotations

import pytest

from ocu_server.arena import Arena, load_arena
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.intent.availability import OperatorStateSample
from ocu_server.trial import OperatorInput, Trial, TrialConfig
from ocu_server.trial.types import Event


@pytest.fixture(scope="module")
def office() -> Arena:
    return load_arena("usar_office")


def _trial(arena: Arena, switcher: str, **kw: object) -> tuple[Trial, list[Event]]:
    trial = Trial(arena, TrialConfig(mode="mi", switcher=switcher, localisation="truth", **kw),
                  seed=1)
    s = arena.scenario.start
    events = trial.step(OperatorInput(goal=Pose2D(s.x + 2.5, s.y, 0.0),
                                      operator_state=OperatorStateSample(focus="ocu")))
    return trial, events


def _drive_like_expert(trial: Trial, until: float, away_at: float | None = None
                       ) -> list[Event]:
    """Teleoperate with the expert's own command (small error); from ``away_at`` the operator
    turns to the secondary-task panel."""
    events: list[Event] = []
    sent_away = False
    while trial.t < until:
        st = trial.snapshot()
        cmd = st.expert_cmd or Twist2D(0.0, 0.0)
        sample = None
        if away_at is not None and trial.t >= away_at and not sent_away:
            sample, sent_away = OperatorStateSample(focus="task"), True
        events += trial.step(OperatorInput(teleop=Twist2D(cmd.v, cmd.w), operator_state=sample))
        if any(e.type == "loa_changed" for e in events):
            break
    return events


def _changes(events: list[Event]) -> list[Event]:
    return [e for e in events if e.type == "loa_changed"]


@pytest.mark.parametrize("switcher", ["ca", "hier"])
def test_operator_turns_to_secondary_task_then_robot_takes_over(office: Arena,
                                                                switcher: str) -> None:
    trial, _ = _trial(office, switcher)
    events = _drive_like_expert(trial, 20.0, away_at=2.0)
    ch = _changes(events)
    assert ch, f"{switcher} did not hand over"
    assert (ch[0].data["initiator"], ch[0].data["new"]) == ("emics", "autonomy")
    d = ch[0].data["decision"]
    assert d["kind"] == switcher and d["rule"] in (1, 2) and "unavailable" in d["reason"]
    assert d["extra"]["cognitive_availability"] > 18.0
    # inside the filter's 25-sample cumulative-mean warm-up (10 samples at 0 deg, then 35 deg)
    # the mean passes 18 deg after 11 samples: 2.2 s after turning away, plus the rule tick
    assert 4.0 <= ch[0].t < 5.0
    assert any(e.type == "operator_state" and not e.data["available"] for e in events)


@pytest.mark.parametrize("switcher", ["ca", "hier", "fuzzy"])
def test_attentive_good_driver_keeps_control(office: Arena, switcher: str) -> None:
    trial, _ = _trial(office, switcher)
    events = _drive_like_expert(trial, 12.0)
    assert not _changes(events)


def test_hier_streams_intent_over_the_waypoints(office: Arena) -> None:
    trial, events = _trial(office, "hier")
    for _ in range(60):
        events += trial.step()
    intent = trial.snapshot().intent
    assert intent is not None
    assert [g["name"] for g in intent["goals"]] == list(office.scenario.waypoints)
    assert abs(sum(g["p"] for g in intent["goals"]) - 1.0) < 1e-3
    assert any(e.type == "intent" for e in events)


def _until(trial: Trial, pred: object, limit: float, inp: OperatorInput | None = None
           ) -> list[Event]:
    events: list[Event] = []
    while trial.t < limit:
        events += trial.step(inp or OperatorInput())
        if pred(events):  # type: ignore[operator]
            break
    return events


def _offer(events: list[Event]) -> bool:
    return any(e.type == "negotiation" and e.data["phase"] == "started" for e in events)


def test_nemics_unanswered_offer_wins_at_the_deadline(office: Arena) -> None:
    trial, events = _trial(office, "nemics")
    events += _until(trial, _offer, 10.0)
    started = next(e for e in events if e.type == "negotiation" and e.data["phase"] == "started")
    assert started.data["initiator"] == "emics" and started.data["ai_offer"] == "autonomy"
    assert not _changes(events)  # an offer is not a switch
    assert trial.snapshot().negotiation["phase"] == "active"  # type: ignore[index]
    events = _until(trial, lambda ev: bool(_changes(ev)), started.t + 8.0)
    ch = _changes(events)[0]
    assert ch.data["new"] == "autonomy" and ch.data["initiator"] == "emics"
    assert ch.t == pytest.approx(started.t + 6.2, abs=1e-6)  # first tick with t > 6 s
    assert trial.snapshot().negotiation["agreed"] == "autonomy"  # type: ignore[index]


def test_nemics_refused_offer_means_no_switch(office: Arena) -> None:
    trial, events = _trial(office, "nemics")
    events += _until(trial, _offer, 10.0)
    events = trial.step(OperatorInput(negotiation="refuse"))
    events += _until(trial, lambda ev: any(e.type == "negotiation" and e.data["phase"] == "agreed"
                                           for e in ev), trial.t + 8.0)
    agreed = next(e for e in events if e.type == "negotiation" and e.data["phase"] == "agreed")
    assert agreed.data["loa"] == "teleoperation" and agreed.data["by"] == "operator"
    assert not _changes(events) and trial.loa.value == "teleoperation"


def test_nemics_accept_switches_at_once(office: Arena) -> None:
    trial, events = _trial(office, "nemics")
    events += _until(trial, _offer, 10.0)
    events = _until(trial, lambda ev: bool(_changes(ev)), trial.t + 1.0,
                    OperatorInput(negotiation="accept"))
    assert _changes(events)[0].data["new"] == "autonomy"


def test_nemics_stop_during_negotiation_stops_and_cancels(office: Arena) -> None:
    trial, events = _trial(office, "nemics")
    events += _until(trial, _offer, 10.0)
    events = trial.step(OperatorInput(loa="stop"))
    assert _changes(events)[0].data["new"] == "stop"
    assert any(e.type == "negotiation" and e.data["phase"] == "cancelled" for e in events)
    assert trial.snapshot().cmd == Twist2D(0.0, 0.0)
    assert trial.snapshot().negotiation["phase"] == "disabled"  # type: ignore[index]


def test_nemics_operator_press_is_an_offer_the_ai_concedes_to(office: Arena) -> None:
    trial = Trial(office, TrialConfig(mode="mi", switcher="nemics", localisation="truth"),
                  seed=1)
    trial.step()  # the negotiation is enabled by the first utility delta
    events = trial.step(OperatorInput(loa="autonomy"))
    assert not _changes(events)
    events = _until(trial, lambda ev: bool(_changes(ev)), 8.0)
    ch = _changes(events)[0]
    assert ch.data["initiator"] == "operator" and ch.data["new"] == "autonomy"
    assert ch.t < 1.0  # no goal: E = 0, delta = 0 -> the AI concedes on the first tick


def test_answer_without_offer_is_refused_with_a_reason(office: Arena) -> None:
    trial = Trial(office, TrialConfig(mode="mi", switcher="fuzzy", localisation="truth"))
    events = trial.step(OperatorInput(negotiation="accept"))
    assert [e.data["reason"] for e in events if e.type == "negotiation_refused"] == [
        "no offer to answer"]


def test_simulated_operator_answers_offers_after_a_latency(office: Arena) -> None:
    import numpy as np

    from ocu_server.operators.negotiation import (
        NegotiatingOperator,
        NegotiationParams,
        with_negotiation,
    )
    from ocu_server.operators.waypoints import IdleOperator

    idle = IdleOperator(office)
    assert with_negotiation(idle, "fuzzy", 0) is idle  # only negotiating switchers get it
    op = NegotiatingOperator(idle, np.random.default_rng(1), NegotiationParams(p_accept=1.0))
    trial, events = _trial(office, "nemics")
    offer_t = None
    while trial.t < 20.0 and not _changes(events):
        events = trial.step(op.act(trial.snapshot(), events))
        if offer_t is None and _offer(events):
            offer_t = trial.t
    assert offer_t is not None and op.answers and op.answers[0][1] == "accept"
    assert op.answers[0][0] - offer_t > 0.2  # answered after a latency, not at once
    ch = _changes(events)
    assert ch and ch[0].data["new"] == "autonomy"
    assert ch[0].t < offer_t + 6.0  # accepted before the deadline
