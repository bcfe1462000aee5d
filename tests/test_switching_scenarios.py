"""EMICS inside the simulated arenas: the scenario behaviours of issue 3."""

from __future__ import annotations

import math

import pytest

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.switching import Emics, ThresholdSwitcher
from ocu_server.trial import OperatorInput, Trial, TrialConfig
from ocu_server.trial.runner import make_operator, run_trial


@pytest.fixture(scope="module")
def training():
    return load_arena("training")


def _loa_changes(events, initiator=None):
    return [e for e in events if e.type == "loa_changed"
            and (initiator is None or e.data["initiator"] == initiator)]


def test_mi_idle_operator_goal_ahead_emics_hands_over_to_autonomy() -> None:
    office = load_arena("usar_office")
    start = office.scenario.start
    assert abs(start.theta) < 1e-9  # facing +x along the corridor
    trial = Trial(office, TrialConfig(mode="mi"), seed=2)
    ahead = Pose2D(start.x + 2.5, start.y, 0.0)  # straight down the free corridor
    events = trial.step(OperatorInput(goal=ahead))
    assert trial.snapshot().goal_status == "active"
    while trial.t < 10.0 and not _loa_changes(events):
        events = trial.step()
    changes = _loa_changes(events, "emics")
    assert changes, "EMICS did not take over within 10 s"
    ch = changes[0]
    assert (ch.data["previous"], ch.data["new"]) == ("teleoperation", "autonomy")
    # From standstill the expert asks for >= 0.1 m/s: raw error 0.1; the 16-tick warm-up mean
    # reaches 0.1 on tick 16 and the switch comes on tick 17 (3.4 s of 5 Hz switcher ticks).
    assert 3.0 <= ch.t <= 4.0
    assert ch.data["decision"]["error_ema"] >= 0.0736
    assert "large" in ch.data["reason"]
    # ...and the robot then drives itself to the goal.
    while trial.t < 40.0 and trial.snapshot().goal_status == "active":
        trial.step()
    assert trial.snapshot().goal_status == "succeeded"


def test_ri_refuses_operator_loa_requests_with_a_reason(training) -> None:
    trial = Trial(training, TrialConfig(mode="ri"), seed=0)
    for loa in ("autonomy", "teleoperation"):
        events = trial.step(OperatorInput(loa=loa))
        refused = [e for e in events if e.type == "loa_refused"]
        assert refused, loa
        assert "ri" in refused[0].data["reason"] and refused[0].data["initiator"] == "operator"
    # stop is the one button that always works (safety)
    events = trial.step(OperatorInput(loa="stop"))
    assert _loa_changes(events, "operator")[0].data["new"] == "stop"


def test_hi_operator_switches_and_emics_never_does(training) -> None:
    res = run_trial(training, TrialConfig(mode="hi"),
                    make_operator("idle", training, 0), 0, max_time_s=30.0)
    assert res.summary["loa_switches"]["emics"] == 0
    trial = Trial(training, TrialConfig(mode="hi"), seed=0)
    events = trial.step(OperatorInput(loa="autonomy"))
    assert _loa_changes(events, "operator")[0].data["new"] == "autonomy"


def test_threshold_switches_more_often_than_fuzzy_on_recorded_inputs() -> None:
    """Record (expert_v, cmd_v, goal_active) at 5 Hz from a teleoperated trial in which the
    operator first explores for 60 s without a goal, then drives the route; replay the same
    inputs through both switchers. The threshold switcher (no clamp, no goal gating, as in the
    original pilot) keeps firing while the operator explores; EMICS is frozen then."""
    arena = load_arena("sim_maze")
    trial = Trial(arena, TrialConfig(mode="teleop", switcher="none"), seed=5)
    op = make_operator("scripted", arena, 5)
    samples: list[tuple[float, float, bool]] = []
    events: list = []
    while trial.t < 150.0:
        inp = op.act(trial.snapshot(), events)
        if trial.t < 60.0 and inp.goal is not None:
            inp = OperatorInput(teleop=inp.teleop)  # exploring: no goal clicked yet
            op._goal_sent = None  # type: ignore[attr-defined]  # click it once exploring ends
        events = trial.step(inp)
        if trial.tick % 4 == 0:  # the 5 Hz switcher tick
            s = trial.snapshot()
            expert_v = s.expert_cmd.v if s.expert_cmd is not None else 0.0
            samples.append((expert_v, s.cmd.v, s.goal_status == "active"))
    assert not samples[0][2] and samples[-1][2]
    fuzzy, threshold = Emics(), ThresholdSwitcher()
    n_fuzzy = sum(fuzzy.update(*x).switch for x in samples)
    n_threshold = sum(threshold.update(*x).switch for x in samples)
    assert n_threshold >= 3
    assert n_threshold > n_fuzzy


def test_mi_summary_counts_switches_and_time_in_loa(training) -> None:
    res = run_trial(training, TrialConfig(mode="mi"), make_operator("idle", training, 1), 1,
                    max_time_s=60.0)
    s = res.summary
    assert s["loa_switches"]["total"] == sum(
        s["loa_switches"][k] for k in ("operator", "emics", "system"))
    assert math.isclose(sum(s["time_in_loa_s"].values()), s["sim_time_s"], abs_tol=1e-6)


def test_teleop_through_trial_keeps_command_until_deadman(training) -> None:
    trial = Trial(training, TrialConfig(mode="teleop", deadman_s=0.5), seed=0)
    trial.step(OperatorInput(teleop=Twist2D(0.2, 0.0)))
    for _ in range(9):  # 0.45 s: still held
        trial.step()
    assert trial.snapshot().cmd.v == pytest.approx(0.2)
    for _ in range(3):
        trial.step()
    assert trial.snapshot().cmd.v == 0.0


@pytest.mark.parametrize("seed", [1, 2])
def test_autonomy_degraded_in_noise_region_emics_hands_back_to_teleoperation(seed: int) -> None:
    """MI, the robot driving itself A -> B: inside the laser-noise region phantom obstacles
    stall it while the expert (perfect map) still asks for >= 0.1 m/s, so EMICS hands control
    back to the operator; with the noise off the same leg runs without any switch."""
    arena = load_arena("sim_maze")
    b = arena.scenario.waypoints["B"]

    def run(noise: bool) -> Trial:
        trial = Trial(arena, TrialConfig(mode="mi", initial_loa="autonomy", laser_noise=noise),
                      seed=seed)
        trial.step(OperatorInput(goal=Pose2D(b.x, b.y, b.theta)))
        while trial.t < 110.0:
            trial.step()
        return trial

    noisy = run(True)
    noise_on = [e.t for e in noisy.events if e.type == "noise" and e.data["active"]]
    assert noise_on, "the route did not enter the noise region"
    handback = [e for e in _loa_changes(noisy.events, "emics")
                if (e.data["previous"], e.data["new"]) == ("autonomy", "teleoperation")]
    assert handback, "EMICS did not hand control back in the noise region"
    first = handback[0]
    assert noise_on[0] < first.t < noise_on[0] + 30.0
    assert "large" in first.data["reason"]
    clean = run(False)
    assert _loa_changes(clean.events) == []
