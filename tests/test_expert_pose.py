"""The expert plans from the localisation estimate by default; the true pose is an ablation."""

from __future__ import annotations

from ocu_server.arena import load_arena
from ocu_server.experiment.study import Condition, StudyDefinition
from ocu_server.geometry import Pose2D
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial


def test_expert_pose_option_selects_estimate_or_truth() -> None:
    arena = load_arena("training")
    assert TrialConfig().expert_pose == "estimate"
    for kind in ("estimate", "truth"):
        trial = Trial(arena, TrialConfig(mode="autonomy", switcher="none", expert_pose=kind), 3)
        trial._estimate = Pose2D(9.0, 9.0, 0.0)  # a (wrong) belief, far from the truth
        truth = trial.body.state.pose
        assert trial._expert_pose(truth) == (trial._estimate if kind == "estimate" else truth)


def test_study_sensing_options_reach_the_trial_config() -> None:
    d = StudyDefinition(name="s", conditions=[Condition(name="MI", mode="mi")],
                        expert_pose="truth", laser_rate_hz=40)
    cfg = d.trial_config(d.conditions[0])
    assert cfg.expert_pose == "truth" and cfg.laser.rate_hz == 40 and cfg.sim_rate_hz == 40
    d10 = StudyDefinition(name="s", conditions=[Condition(name="MI", mode="mi")])
    cfg10 = d10.trial_config(d10.conditions[0])
    assert cfg10.expert_pose == "estimate" and cfg10.laser.rate_hz == 10
