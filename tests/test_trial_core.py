"""The Trial step: determinism, LOA gating of commands, deadman, route progress, events."""

from __future__ import annotations

import math

import pytest

from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.trial import OperatorInput, Trial, TrialConfig
from ocu_server.trial.runner import make_operator, run_trial


@pytest.fixture(scope="module")
def maze():
    return load_arena("sim_maze")


def _drive(trial: Trial, v: float, w: float, seconds: float) -> None:
    for _ in range(round(seconds / trial.dt)):
        trial.step(OperatorInput(teleop=Twist2D(v, w)))


def test_teleop_moves_robot_forward(maze) -> None:
    trial = Trial(maze, TrialConfig(mode="teleop"), seed=1)
    p0 = trial.snapshot().pose
    _drive(trial, 0.3, 0.0, 2.0)
    p1 = trial.snapshot().pose
    moved = math.hypot(p1.x - p0.x, p1.y - p0.y)
    # 0.6 s ramp at 0.5 m/s^2 then 0.3 m/s: 0.09 + 1.4 * 0.3 = 0.51 m (minus one tick of latency)
    assert 0.40 < moved < 0.52
    assert trial.snapshot().loa == "teleoperation"


def test_deadman_zeroes_a_stale_command(maze) -> None:
    trial = Trial(maze, TrialConfig(mode="teleop"), seed=1)
    trial.step(OperatorInput(teleop=Twist2D(0.3, 0.0)))
    events = []
    for _ in range(40):  # 2 s without a fresh teleop command
        events += trial.step()
    assert any(e.type == "deadman" for e in events)
    st = trial.snapshot()
    assert st.cmd == Twist2D(0.0, 0.0)
    assert abs(st.velocity.v) < 1e-9


def test_autonomy_mode_refuses_teleoperation_with_reason(maze) -> None:
    trial = Trial(maze, TrialConfig(mode="autonomy"), seed=1)
    events = trial.step(OperatorInput(loa="teleoperation"))
    refused = [e for e in events if e.type == "loa_refused"]
    assert refused and refused[0].data["reason"]
    assert trial.snapshot().loa == "autonomy"


def test_loa_change_zeroes_command_and_is_logged(maze) -> None:
    trial = Trial(maze, TrialConfig(mode="hi"), seed=1)
    _drive(trial, 0.3, 0.0, 1.0)
    events = trial.step(OperatorInput(teleop=Twist2D(0.3, 0.0), loa="stop"))
    changes = [e for e in events if e.type == "loa_changed"]
    assert len(changes) == 1
    assert changes[0].data["initiator"] == "operator"
    assert changes[0].data["previous"] == "teleoperation"
    assert changes[0].data["new"] == "stop"
    assert trial.snapshot().cmd == Twist2D(0.0, 0.0)


def test_same_seed_same_inputs_bit_identical(maze) -> None:
    def run() -> tuple[object, ...]:
        trial = Trial(maze, TrialConfig(mode="hi"), seed=7)
        trial.step(OperatorInput(goal=Pose2D(-3.9, 5.8, -1.57)))
        for k in range(200):
            trial.step(OperatorInput(teleop=Twist2D(0.2, 0.3 * math.sin(k / 10))))
        s = trial.snapshot()
        assert s.scan is not None
        return (s.pose, s.pose_estimate, s.error_ema, tuple(s.scan.ranges.tolist()),
                tuple((e.t, e.type) for e in trial.events))

    assert run() == run()


def test_unreachable_goal_is_aborted_with_reason(maze) -> None:
    trial = Trial(maze, TrialConfig(mode="autonomy"), seed=1)
    events = trial.step(OperatorInput(goal=Pose2D(100.0, 100.0, 0.0)))
    status = [e for e in events if e.type == "goal_status"]
    assert status and status[-1].data["status"] == "aborted"
    assert status[-1].data["reason"]


def test_headless_run_is_deterministic(maze) -> None:
    cfg = TrialConfig(mode="autonomy")
    a = run_trial(maze, cfg, make_operator("waypoints", maze, 3), 3, max_time_s=40.0)
    b = run_trial(maze, cfg, make_operator("waypoints", maze, 3), 3, max_time_s=40.0)
    for key in ("wall_time_s", "real_time_factor"):
        a.summary.pop(key)
        b.summary.pop(key)
    assert a.summary == b.summary
    assert [e.to_dict() for e in a.events] == [e.to_dict() for e in b.events]
    assert a.summary["path_length_m"] > 2.0
