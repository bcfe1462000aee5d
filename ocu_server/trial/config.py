"""Configuration of one Trial: rates, robot, sensors, navigation, switcher, safety.

All defaults are the 2017 experiment's numbers (``shared/reference/EMICS.md``). Rates are in Hz
and must divide the simulation rate, so every sub-rate lands on whole ticks (deterministic).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ocu_server.intent.availability import OperatorStateConfig
from ocu_server.intent.boir import BoirConfig
from ocu_server.nav.localization import ParticleFilterConfig
from ocu_server.nav.navigator import NavigatorConfig, autonomy_config, expert_config
from ocu_server.nav.vfh import VfhConfig
from ocu_server.sim.laser import LaserConfig
from ocu_server.sim.limits import RobotLimits
from ocu_server.switching import ControlMode, EmicsConfig, ThresholdConfig
from ocu_server.switching.switchers import CaConfig, HierConfig, NemicsConfig

#: The registered switchers (``switching/switchers``) plus ``none``; a test keeps them in step.
SwitcherKind = Literal["fuzzy", "threshold", "ca", "hier", "nemics", "none"]
LocalisationKind = Literal["amcl", "truth"]
ExpertPoseKind = Literal["estimate", "truth"]


class SharedControlConfig(BaseModel):
    """Shared control (FOLLOWUPS.md section 6): ``w = alpha w_op + (1 - alpha) w_avoid``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    alpha: float = Field(0.5, ge=0.0, le=1.0, description="weight of the operator's turn rate")
    vfh: VfhConfig = Field(default_factory=VfhConfig)


def _divides(base_hz: float, sub_hz: float) -> bool:
    ratio = base_hz / sub_hz
    return abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1


class TrialConfig(BaseModel):
    """Everything that defines how a Trial runs (besides the arena and the seed)."""

    model_config = ConfigDict(extra="forbid")

    mode: ControlMode = ControlMode.MI
    switcher: SwitcherKind = "fuzzy"
    initial_loa: Literal["stop", "teleoperation", "autonomy", "shared"] | None = Field(
        default=None, description="LOA at t = 0; None = the mode's default")
    sim_rate_hz: float = Field(default=20.0, gt=0.0, le=1000.0,
                               description="simulation (truth) rate, Hz")
    nav_rate_hz: float = Field(default=10.0, gt=0.0, description="navigation controller rate, Hz")
    limits: RobotLimits = Field(default_factory=RobotLimits)
    laser: LaserConfig = Field(default_factory=LaserConfig)
    localisation: LocalisationKind = Field(
        default="amcl", description="'amcl': particle filter on odometry + noisy laser; "
                                    "'truth': the robot knows its true pose")
    expert_pose: ExpertPoseKind = Field(
        default="estimate", description="the pose the expert plans from: 'estimate' = the "
        "robot's localisation estimate (the paper's wording; the default); 'truth' = the true "
        "pose (an ablation: the expert then ignores localisation error)")
    particle_filter: ParticleFilterConfig = Field(default_factory=ParticleFilterConfig)
    autonomy: NavigatorConfig = Field(default_factory=autonomy_config)
    expert: NavigatorConfig = Field(default_factory=expert_config)
    emics: EmicsConfig = Field(default_factory=EmicsConfig)
    threshold: ThresholdConfig = Field(default_factory=ThresholdConfig)
    ca: CaConfig = Field(default_factory=CaConfig)
    hier: HierConfig = Field(default_factory=HierConfig)
    nemics: NemicsConfig = Field(default_factory=NemicsConfig)
    operator_state: OperatorStateConfig = Field(
        default_factory=OperatorStateConfig,
        description="cognitive availability signal (intent/availability.py)")
    intent: BoirConfig = Field(default_factory=BoirConfig,
                               description="BOIR intent recognition (intent/boir.py)")
    shared: SharedControlConfig = Field(default_factory=SharedControlConfig,
                                        description="the shared-control LOA (nav/vfh.py)")
    laser_noise: bool = Field(default=True, description="enable the arena's laser-noise regions")
    weak_comms: bool = Field(default=True, description="enable the arena's weak-comms regions")
    deadman_s: float | None = Field(
        default=0.5, gt=0.0, description="teleop command expires after this long without a "
                                         "fresh one (s); None disables")
    stop_latch: bool = Field(
        default=True, description="a STOP requested by a person holds until a person chooses "
                                  "another LOA (switchers frozen meanwhile); False: the 2017 "
                                  "EMICS toggle may take stop to teleoperation")
    waypoint_radius_m: float = Field(default=0.5, gt=0.0,
                                     description="a route waypoint counts as reached "
                                                 "within this distance (m)")
    collision_cooldown_s: float = Field(
        default=0.5, ge=0.0, description="out-of-contact time that ends a collision episode (s)")
    max_time_s: float | None = Field(default=None, gt=0.0, description="trial time limit (s)")

    @model_validator(mode="after")
    def _rates_divide(self) -> TrialConfig:
        rates = {"nav_rate_hz": self.nav_rate_hz, "laser.rate_hz": self.laser.rate_hz,
                 "emics.rate_hz": self.emics.rate_hz, "threshold.rate_hz": self.threshold.rate_hz,
                 "ca.rate_hz": self.ca.rate_hz, "hier.rate_hz": self.hier.rate_hz,
                 "nemics.rate_hz": self.nemics.rate_hz,
                 "operator_state.rate_hz": self.operator_state.rate_hz,
                 "intent.rate_hz": self.intent.rate_hz}
        for name, hz in rates.items():
            if not _divides(self.sim_rate_hz, hz):
                raise ValueError(f"{name}={hz} must divide sim_rate_hz={self.sim_rate_hz} "
                                 "(sub-rates run on whole simulation ticks)")
        return self
