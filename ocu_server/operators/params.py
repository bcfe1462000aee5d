"""Parameters of the simulated human operator (:class:`~ocu_server.operators.human.HumanOperator`).

One :class:`OperatorParams` is one person: how they drive (:class:`TeleopSkill`), how a secondary
task takes their attention (:class:`Attention`), when they switch LOA themselves
(:class:`SwitchingStyle`), how they react to the switcher's switches (:class:`Compliance`) and how
often they leave the expert's path on purpose (:class:`Exploration`). Units: m, m/s, rad, rad/s,
s, probabilities in [0, 1], rates per minute of simulated time.

Every default has a provenance in ``docs/operators.md``: the seed study's *method* (robot,
pad, task design), a cited human-factors result, or a stated assumption. None is chosen from
the seed study's *results* (completion times, switch counts, % autonomy, task times, TLX): those
are what a simulated study is checked against (``ocu-sim replicate``). A population of people is
:class:`~ocu_server.operators.population.PopulationModel`.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

PreferredLoa = Literal["teleoperation", "autonomy"]


class TeleopSkill(BaseModel):
    """How the person drives by joystick (teleoperation LOA)."""

    model_config = ConfigDict(extra="forbid")

    speed_mps: float = Field(0.36, gt=0.0, le=0.4,
                             description="preferred cruise speed on a straight, m/s")
    min_turn_speed_frac: float = Field(
        0.3, ge=0.0, le=1.0, description="fraction of the cruise speed kept while turning "
        "towards a point 90 deg off the heading (speed scales with cos of the heading error), 1")
    lookahead_m: float = Field(0.6, gt=0.05, le=3.0,
                               description="how far ahead along the path the person aims, m")
    turn_in_place_rad: float = Field(
        1.0, gt=0.0, le=3.2, description="heading error above which the person stops and "
        "turns on the spot, rad")
    max_turn_rate: float = Field(0.8, gt=0.0, le=0.8,
                                 description="largest turn rate the person commands, rad/s")
    reaction_time_s: float = Field(0.4, ge=0.0, le=3.0,
                                   description="delay between what the OCU shows and the "
                                               "stick reacting to it, s")
    steering_noise: float = Field(0.08, ge=0.0, le=1.0,
                                  description="std of the (correlated) steering error, rad/s")
    steering_noise_tau_s: float = Field(1.0, gt=0.0, le=30.0,
                                        description="correlation time of the steering error, s")
    replan_period_s: float = Field(1.0, gt=0.0, le=30.0,
                                   description="how often the person re-reads the map for the "
                                               "way to the goal, s")
    view_range_m: float = Field(3.0, gt=0.0, le=30.0,
                                description="distance within which the person sees obstacles "
                                            "that are not on the map (camera), m")
    view_half_angle_rad: float = Field(0.6, gt=0.0, le=2.4,
                                       description="half the camera's horizontal field of view, "
                                                   "rad")
    confirm_scans: int = Field(2, ge=1, le=20,
                               description="scans that must show an unmapped obstacle before the "
                                           "person plans around it, count")
    caution_distance_m: float = Field(0.8, ge=0.0, le=5.0,
                                      description="the person slows down when something in the "
                                                  "robot's way is nearer than this, m")
    stop_distance_m: float = Field(0.3, ge=0.0, le=2.0,
                                   description="... and stops going forward when nearer than "
                                               "this (measured from the laser), m")


class Attention(BaseModel):
    """How a secondary task (a series of mental-rotation cards) takes the person's attention."""

    model_config = ConfigDict(extra="forbid")

    items_per_series: int = Field(10, ge=1, le=100,
                                  description="cards per secondary-task series without task "
                                              "content, count")
    card_base_s: float = Field(1.0, gt=0.0, le=30.0,
                               description="time per card at 0 deg rotation (encoding, "
                                           "comparison, response), s")
    rotation_rate_deg_s: float = Field(60.0, gt=1.0, le=1000.0,
                                       description="mental rotation rate: the card time grows "
                                                   "by angle / rate, deg/s")
    card_response_s: float = Field(0.5, ge=0.0, le=30.0,
                                   description="saying the answer and moving to the next card, "
                                               "s")
    card_time_cv: float = Field(0.3, ge=0.0, le=2.0,
                                description="coefficient of variation of a card's time "
                                            "(log-normal, per card), 1")
    default_angle_deg: float = Field(120.0, ge=0.0, le=180.0,
                                     description="rotation angle assumed for an item without "
                                                 "card content, deg")
    floor_plan_item_s: float = Field(6.0, gt=0.0, le=120.0,
                                     description="time per item marked on a floor plan "
                                                 "(victim, hazard, path), s")
    start_delay_s: float = Field(0.5, ge=0.0, le=30.0,
                                 description="from the prompt to starting the first card (reading "
                                             "it, taking the hand off the stick), s")
    resumption_lag_s: float = Field(2.0, ge=0.0, le=30.0,
                                    description="after the last answer, time before the person "
                                                "is back on the robot (stick, LOA decisions), s")
    error_rate: float = Field(0.03, ge=0.0, le=1.0,
                              description="probability of a wrong answer per card, 1")
    drive_during_task: bool = Field(
        False, description="keeps driving (degraded) while doing the task in teleoperation; "
        "otherwise lets go of the stick for the task's duration")
    dual_task_speed_factor: float = Field(0.5, gt=0.0, le=1.0,
                                          description="cruise speed multiplier while driving "
                                                      "during the task, 1")
    dual_task_noise_factor: float = Field(2.0, ge=1.0, le=10.0,
                                          description="steering-noise multiplier while driving "
                                                      "during the task, 1")
    dual_task_reaction_factor: float = Field(2.0, ge=1.0, le=10.0,
                                             description="reaction-time multiplier while driving "
                                                         "during the task, 1")
    dual_task_time_factor: float = Field(1.2, ge=1.0, le=5.0,
                                         description="card-time multiplier while driving at the "
                                                     "same time, 1")
    monitor_factor: float = Field(3.0, ge=1.0, le=20.0,
                                  description="how much slower the person notices autonomy "
                                              "trouble at full secondary-task load (the delay "
                                              "is x (1 + (factor - 1) x load)), 1")


class SwitchingStyle(BaseModel):
    """When the person switches LOA themselves (modes ``hi`` and ``mi``)."""

    model_config = ConfigDict(extra="forbid")

    preferred_loa: PreferredLoa = Field(
        "autonomy", description="the LOA the person returns to when nothing calls for the other")
    initial_switch_s: float = Field(3.0, ge=0.0, le=120.0,
                                    description="time after the start before the person first "
                                                "selects the preferred LOA, s")
    delegate_for_tasks: bool = Field(True, description="hands over to autonomy for a "
                                                       "secondary task")
    delegate_delay_s: float = Field(1.5, ge=0.0, le=30.0,
                                    description="from the task prompt to pressing autonomy, s")
    resume_delay_s: float = Field(0.5, ge=0.0, le=30.0,
                                  description="after the resumption lag, the time to press the "
                                              "preferred LOA's button, s")
    notice_delay_s: float = Field(2.0, ge=0.0, le=60.0,
                                  description="mean time to notice autonomy trouble once it is "
                                              "there (stall, reversing, slow progress, aborted "
                                              "goal), s")
    notice_delay_sd_s: float = Field(1.0, ge=0.0, le=30.0,
                                     description="std of the noticing time per episode, s")
    stall_speed_mps: float = Field(0.05, ge=0.0, le=0.4,
                                   description="slower than this counts as stalled, m/s")
    stall_time_s: float = Field(4.0, gt=0.0, le=60.0,
                                description="stalled this long is trouble, s")
    reverse_time_s: float = Field(1.5, gt=0.0, le=60.0,
                                  description="reversing this long is trouble, s")
    progress_window_s: float = Field(10.0, gt=1.0, le=120.0,
                                     description="window over which progress towards the goal "
                                                 "is judged, s")
    slow_progress_mps: float = Field(0.12, ge=0.0, le=0.4,
                                     description="getting closer to the goal (along the map's "
                                                 "path) slower than this is trouble, m/s")
    handback_after_s: float = Field(5.0, ge=0.0, le=600.0,
                                    description="mean time the reason for being in the "
                                                "non-preferred LOA must have been gone (no "
                                                "visible laser noise, no trouble, no task) "
                                                "before the person returns to the preferred one "
                                                "(gamma, shape 4), s")
    switch_rate_per_min: float = Field(0.0, ge=0.0, le=30.0,
                                       description="rate of spontaneous switches to the other "
                                                   "LOA (Poisson), 1/min")
    min_dwell_s: float = Field(6.0, ge=0.0, le=120.0,
                               description="no voluntary switch sooner than this after any LOA "
                                           "change, s")


class Compliance(BaseModel):
    """How the person reacts to a switch by the switcher (EMICS; modes ``mi``, ``ri``).

    A switch is kept when it agrees with the LOA the person's own decision rules would choose
    at that moment (autonomy while busy with a task; teleoperation while they see trouble; their
    preferred LOA otherwise; never autonomy while on a deliberate detour); otherwise the person
    switches back after the revert delay, where the mode permits it."""

    model_config = ConfigDict(extra="forbid")

    revert_delay_s: float = Field(2.5, ge=0.0, le=60.0,
                                  description="mean time from the switch to switching back when "
                                              "not accepting (alarm, speech ~1.2 s, decision), s")
    revert_delay_sd_s: float = Field(0.8, ge=0.0, le=30.0,
                                     description="std of the revert time, s")


class Exploration(BaseModel):
    """Deliberate detours off the expert's path while teleoperating (looking at something)."""

    model_config = ConfigDict(extra="forbid")

    detour_rate_per_min: float = Field(0.3, ge=0.0, le=30.0,
                                       description="rate of starting a detour while "
                                                   "teleoperating (Poisson), 1/min")
    detour_distance_m: float = Field(1.5, gt=0.0, le=10.0,
                                     description="mean distance from the robot to the detour's "
                                                 "point, m")
    min_offset_m: float = Field(0.8, ge=0.0, le=10.0,
                                description="the detour's point is at least this far from the "
                                            "path to the goal, m")
    dwell_s: float = Field(2.0, ge=0.0, le=60.0,
                           description="time spent looking around at the detour's point, s")
    max_detour_s: float = Field(25.0, gt=0.0, le=300.0,
                                description="a detour is given up after this long, s")


class OperatorParams(BaseModel):
    """One simulated person. See the module docstring and ``docs/operators.md``."""

    model_config = ConfigDict(extra="forbid")

    teleop: TeleopSkill = Field(default_factory=TeleopSkill)
    attention: Attention = Field(default_factory=Attention)
    switching: SwitchingStyle = Field(default_factory=SwitchingStyle)
    compliance: Compliance = Field(default_factory=Compliance)
    exploration: Exploration = Field(default_factory=Exploration)
    reclick_delay_s: float = Field(2.0, ge=0.0, le=60.0,
                                   description="an aborted or cancelled route goal is clicked "
                                               "again after this long, s")
