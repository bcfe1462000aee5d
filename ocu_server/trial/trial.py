"""The Trial: one deterministic fixed-rate step that advances the world, the robot's sensing and
autonomy, the expert, the switcher and the tasks by one tick, given the operator's inputs.

A Trial is a pure function of (arena, config, seed, input sequence): it never reads a clock.
The server runs it under a real-time loop; headless runs step it as fast as the CPU allows.

Order of one tick (dt = 1 / sim_rate_hz), at simulated time t (before the tick):
  1. operator inputs arrive (through the weak-comms uplink when the robot is in such a region);
  2. deadman check on the held teleop command;
  3. laser scan (at the laser rate; noise applied to the robot's copy inside noise regions),
     odometry, localisation;
  4. navigation at the controller rate: the robot's own Navigator (on its estimate and noisy
     scan) while it is in control, the expert (static map, the localisation estimate or, as
     an ablation, the true pose; true velocity) always while it has a goal;
  5. the switcher at its rate (EMICS or threshold), which may toggle the LOA;
  6. the LOA multiplexer picks the command (zero on the tick of an LOA change);
  7. the robot body moves under that command (collisions counted per contact episode);
  8. regions (noise, tasks, comms), route progress and the clock advance.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np

from ocu_server.arena import Arena
from ocu_server.geometry import ZERO_TWIST, Pose2D, Twist2D
from ocu_server.nav.localization import ParticleFilter
from ocu_server.nav.navigator import Navigator
from ocu_server.sim.clock import SimClock
from ocu_server.sim.collision import Body, CollisionWorld
from ocu_server.sim.comms import CommsChannel
from ocu_server.sim.kinematics import DiffDrive, RobotState
from ocu_server.sim.laser import Laser
from ocu_server.sim.noise import LaserNoise, NoiseRegionTracker
from ocu_server.sim.odometry import Odometry
from ocu_server.switching import (
    Emics,
    Initiator,
    Loa,
    LoaChange,
    LoaMux,
    SwitchDecision,
    ThresholdSwitcher,
)
from ocu_server.tasks.prompts import TaskManager
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.types import NO_INPUT, Event, OperatorInput, ScanSnapshot, TrialState

_GOAL_IDLE = "idle"


def decision_dict(d: SwitchDecision) -> dict[str, Any]:
    """A switcher decision as plain JSON-ready data (for events, the UI's "why" panel, logs)."""
    return {"kind": d.kind, "switch": d.switch, "error": d.error, "error_ema": d.error_ema,
            "output": None if math.isnan(d.output) else d.output, "speed": d.speed,
            "warming_up": d.warming_up, "locked": d.locked, "gated": d.gated,
            "threshold": d.threshold, "lockout_ticks_left": d.lockout_ticks_left,
            "memberships": d.memberships,
            "rule_activations": [[rule, act] for rule, act in d.rule_activations],
            "reason": d.reason()}


def loa_change_dict(c: LoaChange) -> dict[str, Any]:
    """An LOA change as event data: who, from, to, why (and the EMICS decision inputs)."""
    out: dict[str, Any] = {"initiator": c.initiator.value, "previous": c.previous.value,
                           "new": c.new.value, "reason": c.reason}
    if c.decision is not None:
        out["error_ema"] = c.error_ema
        out["speed"] = c.speed
        out["decision"] = decision_dict(c.decision)
    return out


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class Trial:
    """One run of one arena under one configuration and seed. See the module docstring."""

    def __init__(self, arena: Arena, config: TrialConfig | None = None, seed: int = 0) -> None:
        self.arena = arena
        self.config = cfg = config if config is not None else TrialConfig()
        self.seed = int(seed)
        self.clock = SimClock(cfg.sim_rate_hz)
        self.limits = cfg.limits
        self.events: list[Event] = []

        # One independent random stream per component, all derived from the seed.
        streams = np.random.SeedSequence(self.seed).spawn(5)
        rng_noise, rng_odom, rng_pf, rng_comms, self._rng_misc = (
            np.random.default_rng(s) for s in streams)
        self._rng_noise = rng_noise

        sc = arena.scenario
        start = Pose2D(sc.start.x, sc.start.y, sc.start.theta)
        self._drive = DiffDrive(cfg.limits)
        self._world = CollisionWorld(arena.world, cfg.limits)
        self.body = Body(self._world, self._drive, RobotState(start, 0.0, 0.0),
                         cooldown_s=cfg.collision_cooldown_s)
        self.laser = Laser(arena.world, cfg.laser)
        self._laser_angles = cfg.laser.angles()
        self._noise = LaserNoise()
        noise_regions = ([r for r in sc.regions if r.kind == "laser_noise"]
                         if cfg.laser_noise else [])
        self.noise_tracker = NoiseRegionTracker(noise_regions)
        self._odometry = Odometry(rng_odom)
        self._odometry.reset(start)
        self.localiser: ParticleFilter | None = None
        if cfg.localisation == "amcl":
            self.localiser = ParticleFilter(arena.static_map, cfg.particle_filter, cfg.laser,
                                            rng_pf)
            self.localiser.reset(start)
        self._comms: CommsChannel[OperatorInput] = CommsChannel(rng_comms)

        self.autonomy = Navigator(arena.static_map, cfg.autonomy)
        self.expert = Navigator(arena.static_map, cfg.expert)
        self.switcher: Emics | ThresholdSwitcher | None = None
        if cfg.switcher == "fuzzy":
            self.switcher = Emics(cfg.emics)
        elif cfg.switcher == "threshold":
            self.switcher = ThresholdSwitcher(cfg.threshold)
        initial = Loa(cfg.initial_loa) if cfg.initial_loa is not None else None
        self.mux = LoaMux(cfg.mode, initial)
        self.tasks = TaskManager()

        # Held commands and latest outputs.
        self._teleop_cmd: Twist2D = ZERO_TWIST
        self._teleop_t: float = -math.inf
        self._deadman_fired = False
        self._autonomy_cmd: Twist2D = ZERO_TWIST
        self._expert_cmd: Twist2D | None = None
        self._cmd: Twist2D = ZERO_TWIST
        self._goal: Pose2D | None = None
        self._goal_status: str = _GOAL_IDLE
        self._estimate = start
        self._scan: ScanSnapshot | None = None
        self._error = 0.0
        self._error_ema = 0.0
        self._decision: SwitchDecision | None = None
        self._active_regions: tuple[str, ...] = ()
        self._comms_params: dict[str, float] | None = None
        self._noise_active = False
        self._fresh_scan = False  # a scan arrived that the localiser has not used yet
        self._ended = False       # the time limit was reached

        # Ticks per sub-rate (validated to be whole by TrialConfig).
        self._nav_every = round(cfg.sim_rate_hz / cfg.nav_rate_hz)
        self._laser_every = round(cfg.sim_rate_hz / cfg.laser.rate_hz)
        sw_rate = cfg.emics.rate_hz if cfg.switcher != "threshold" else cfg.threshold.rate_hz
        self._switch_every = round(cfg.sim_rate_hz / sw_rate)

        # Route progress and metrics.
        self.route: list[str] = list(sc.route)
        self.route_index = 0
        self.waypoint_times: list[float] = []
        self.completed = False
        self.path_length_m = 0.0
        self.time_in_loa_s: dict[str, float] = {loa.value: 0.0 for loa in Loa}
        self.loa_switches: dict[str, int] = {"total": 0, **{i.value: 0 for i in Initiator}}
        self._loc_err_sum = 0.0
        self._loc_err_max = 0.0
        self._loc_err_n = 0
        self._pending: list[Event] = []
        self._update_regions(0.0)
        self._check_route(0.0)

    # -- public properties --------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time (s) of the current state."""
        return self.clock.t

    @property
    def tick(self) -> int:
        return self.clock.tick

    @property
    def dt(self) -> float:
        return self.clock.dt

    @property
    def loa(self) -> Loa:
        return self.mux.loa

    @property
    def goal_active(self) -> bool:
        return self._goal_status == "active"

    # -- the step -----------------------------------------------------------------------------
    def step(self, inputs: OperatorInput = NO_INPUT) -> list[Event]:
        """Advance the trial by one simulation tick; returns the events of this tick."""
        t = self.clock.t
        tick = self.clock.tick
        # Events emitted between steps (at construction, by the experimenter's triggers) are
        # delivered with this tick's events; none is ever lost.

        for delivered in self._uplink(t, inputs):
            self._apply_input(t, delivered)
        self._deadman(t)

        state = self.body.state
        if tick % self._laser_every == 0:
            self._sense(t, state.pose)
        self._localise(state.pose)
        if tick % self._nav_every == 0:
            self._navigate(t, state)
        if self.switcher is not None and tick % self._switch_every == 0:
            self._run_switcher(t)

        # Zero on the tick of an LOA change: stale commands never leak into the next LOA.
        cmd = self.mux.select(self._teleop_cmd, self._autonomy_cmd)
        self._cmd = cmd

        before = state.pose
        result = self.body.step(cmd, self.clock.dt)
        if result.new_collision:
            self._emit(t, "collision", count=self.body.collisions,
                       x=result.state.pose.x, y=result.state.pose.y)
        after = result.state.pose
        self.path_length_m += math.hypot(after.x - before.x, after.y - before.y)
        self.time_in_loa_s[self.mux.loa.value] += self.clock.dt

        self.clock.advance()
        t_new = self.clock.t
        self._update_regions(t_new)
        self._check_route(t_new)
        self._track_localisation(after)
        if (self.config.max_time_s is not None and not self.completed
                and t_new >= self.config.max_time_s - 1e-9 and not self._ended):
            self._ended = True
            self._emit(t_new, "trial_end", completed=False, reason="time limit")
        return self.flush_events()

    def flush_events(self) -> list[Event]:
        """Take the events emitted since the last step (at construction, by experimenter
        triggers) now instead of with the next step's events."""
        out, self._pending = self._pending, []
        self.events.extend(out)
        return out

    def run(self, inputs: Iterable[OperatorInput]) -> list[Event]:
        """Step once per input (a recorded command log); returns all events."""
        out: list[Event] = []
        for inp in inputs:
            out.extend(self.step(inp))
        return out

    # -- inputs -------------------------------------------------------------------------------
    def _uplink(self, t: float, inputs: OperatorInput) -> list[OperatorInput]:
        """Pass operator inputs through the weak-comms channel where the robot is in one."""
        has_input = inputs is not NO_INPUT and inputs != NO_INPUT
        params = self._comms_params
        if params is None and self._comms.pending() == 0:
            return [inputs] if has_input else []
        if has_input:
            if params is None:
                self._comms.send(t, inputs, 0.0, 0.0, 0.0)
            else:
                self._comms.send(t, inputs, params["latency_ms"] / 1000.0,
                                 params["jitter_ms"] / 1000.0, params["drop_rate"])
        return [x for x in self._comms.receive(t) if isinstance(x, OperatorInput)]

    def _apply_input(self, t: float, inp: OperatorInput) -> None:
        if inp.loa is not None:
            self.request_loa(t, inp.loa, Initiator.OPERATOR)
        if inp.cancel_goal:
            self.cancel_goal(t)
        if inp.goal is not None:
            self.set_goal(t, inp.goal)
        if inp.teleop is not None:
            v, w = inp.teleop.v, inp.teleop.w
            if not _finite(v, w):
                self._emit(t, "input_rejected", reason="teleop command is not finite")
            else:
                clamped, was_clamped = self.limits.clamp(Twist2D(v, w))
                if was_clamped:
                    self._emit(t, "input_clamped", requested={"v": v, "w": w},
                               applied={"v": clamped.v, "w": clamped.w})
                self._teleop_cmd = clamped
                self._teleop_t = t
                self._deadman_fired = False
        if inp.task_answer is not None:
            prompt, reason = self.tasks.answer(t, inp.task_answer)
            if prompt is None:
                self._emit(t, "task_answer_refused", reason=reason)
            else:
                self._emit(t, "task_answer", id=prompt.id, kind=prompt.kind,
                           duration_s=t - prompt.t_start, answer=inp.task_answer)

    def _deadman(self, t: float) -> None:
        limit = self.config.deadman_s
        if limit is None or self._deadman_fired:
            return
        if t - self._teleop_t > limit + 1e-9 and self._teleop_cmd != ZERO_TWIST:
            self._teleop_cmd = ZERO_TWIST
            self._deadman_fired = True
            if self.mux.loa == Loa.TELEOPERATION:
                self._emit(t, "deadman", reason=f"no teleop command for {limit:.2f} s")

    # -- operator-level actions (also used by the server / experimenter) ----------------------
    def request_loa(self, t: float, loa: str, initiator: Initiator) -> bool:
        """Ask for an LOA change; emits ``loa_changed`` or ``loa_refused``."""
        try:
            target = Loa(loa)
        except ValueError:
            self._emit(t, "loa_refused", requested=loa, initiator=initiator.value,
                       reason=f"unknown LOA {loa!r}")
            return False
        outcome = self.mux.request(target, initiator, t)
        if isinstance(outcome, LoaChange):
            self._on_loa_change(outcome)
            return True
        self._emit(t, "loa_refused", requested=target.value, initiator=initiator.value,
                   reason=outcome.reason)
        return False

    def set_goal(self, t: float, goal: Pose2D) -> str:
        """Give the robot (and the expert) a new goal; returns the goal status."""
        if not _finite(goal.x, goal.y, goal.theta):
            self._emit(t, "goal_status", status="rejected", reason="goal is not finite")
            return "rejected"
        self._goal = goal
        self.autonomy.set_goal(goal, self._estimate)
        self.expert.set_goal(goal, self._expert_pose(self.body.state.pose))
        self._autonomy_cmd = ZERO_TWIST
        self._expert_cmd = None
        status = self.expert.status
        reason = self.expert.status_reason
        if status != "active" and self.autonomy.status == "active":
            status = self.autonomy.status
        self._set_goal_status(t, status, reason)
        return status

    def cancel_goal(self, t: float) -> None:
        if self._goal is None or self._goal_status != "active":
            return
        self.autonomy.cancel()
        self.expert.cancel()
        self._autonomy_cmd = ZERO_TWIST
        self._expert_cmd = None
        self._set_goal_status(t, "cancelled", "cancelled by the operator")

    def trigger_task(self, kind: str = "mental_rotation") -> None:
        """Start a secondary task by hand (experimenter)."""
        if self.tasks.current is None:
            prompt = self.tasks.start(self.clock.t, kind, None)
            self._emit(self.clock.t, "task_prompt", **prompt.to_dict())

    def trigger_noise(self, duration_s: float, sigma_factor: float = 0.2) -> None:
        """Degrade the robot's laser by hand for ``duration_s`` (experimenter)."""
        self.noise_tracker.trigger(self.clock.t, duration_s, sigma_factor)

    # -- internals ----------------------------------------------------------------------------
    def _emit(self, t: float, type_: str, **data: Any) -> None:
        self._pending.append(Event(t=round(t, 9), type=type_, data=data))

    def _on_loa_change(self, change: LoaChange) -> None:
        self.loa_switches["total"] += 1
        self.loa_switches[change.initiator.value] += 1
        self._autonomy_cmd = ZERO_TWIST
        if change.new != Loa.TELEOPERATION:
            self._teleop_cmd = ZERO_TWIST
        if change.new == Loa.AUTONOMY and self._goal is not None and self.goal_active:
            # The robot's planner resumes from where it believes it is now.
            self.autonomy.set_goal(self._goal, self._estimate)
        self._emit(change.t, "loa_changed", **loa_change_dict(change))

    def _set_goal_status(self, t: float, status: str, reason: str | None = None) -> None:
        status = str(status)  # plain str, also for StrEnum values
        if status == self._goal_status and status != "active":
            return
        self._goal_status = status
        g = self._goal
        self._emit(t, "goal_status", status=status, reason=reason,
                   goal=None if g is None else {"x": g.x, "y": g.y, "theta": g.theta})

    def _sense(self, t: float, pose: Pose2D) -> None:
        cfg = self.config.laser
        laser_pose = pose.compose(cfg.mount_x, cfg.mount_y, 0.0)
        ranges = self.laser.scan(pose)
        sigma = self.noise_tracker.sigma_factor(t)
        if sigma > 0.0:
            ranges = LaserNoise(sigma).apply(ranges, self._rng_noise, cfg.range_min, cfg.range_max)
        self._scan = ScanSnapshot(t=t, angle_min=cfg.angle_min, angle_increment=cfg.angle_increment,
                                  range_max=cfg.range_max, ranges=ranges, laser_pose=laser_pose)
        self._fresh_scan = True

    def _localise(self, true_pose: Pose2D) -> None:
        odom = self._odometry.update(true_pose)
        if self.localiser is None:
            self._estimate = true_pose
            return
        if self._fresh_scan and self._scan is not None:
            self.localiser.update(odom, self._scan.ranges)
            self._fresh_scan = False
        else:
            self.localiser.predict(odom)
        self._estimate = self.localiser.estimate()

    def _navigate(self, t: float, state: RobotState) -> None:
        if self._goal is None or self._goal_status != "active":
            self._expert_cmd = None
            return
        # The expert: perfect static map, the robot's pose (its localisation estimate by
        # default, the true pose as an ablation), true velocity, no laser, no recovery.
        self._expert_cmd = self.expert.update(t, self._expert_pose(state.pose), state.v,
                                              state.w, None)
        # The robot's own autonomy, on its estimate and noisy scan, while it is in control.
        if self.mux.loa == Loa.AUTONOMY:
            scan = None
            if self._scan is not None:
                scan = (self._scan.ranges, self._laser_angles,
                        (self.config.laser.mount_x, self.config.laser.mount_y))
            self._autonomy_cmd = self.autonomy.update(t, self._estimate, state.v, state.w, scan)
            status = self.autonomy.status
            if status in ("succeeded", "aborted"):
                self.expert.cancel()
                self._expert_cmd = None
                self._autonomy_cmd = ZERO_TWIST
                self._set_goal_status(t, status, self.autonomy.status_reason)
                return
        else:
            self._autonomy_cmd = ZERO_TWIST
        if self.expert.status == "succeeded":
            # Reached under teleoperation: the expert's goal tolerance decides.
            self.autonomy.cancel()
            self._expert_cmd = None
            self._set_goal_status(t, "succeeded", "goal reached")
        elif self.expert.status == "aborted":
            self._expert_cmd = None
            self.autonomy.cancel()
            self._set_goal_status(t, "aborted", self.expert.status_reason)

    def _expert_pose(self, true_pose: Pose2D) -> Pose2D:
        """The pose the expert plans from (``TrialConfig.expert_pose``)."""
        return self._estimate if self.config.expert_pose == "estimate" else true_pose

    def _run_switcher(self, t: float) -> None:
        assert self.switcher is not None
        expert_v = self._expert_cmd.v if self._expert_cmd is not None else 0.0
        cmd_v = self._cmd.v
        decision = self.switcher.update(expert_v, cmd_v, self.goal_active)
        self._decision = decision
        self._error = decision.error
        self._error_ema = decision.error_ema
        if decision.switch and self.mux.policy.switcher_enabled:
            change = self.mux.switcher_toggle(t, decision)
            if isinstance(change, LoaChange):
                self._on_loa_change(change)

    def _update_regions(self, t: float) -> None:
        pose = self.body.state.pose
        inside = [r for r in self.arena.scenario.regions if r.contains(pose.x, pose.y)]
        names = tuple(r.name for r in inside)
        if names != self._active_regions:
            for name in set(names) - set(self._active_regions):
                self._emit(t, "region", region=name, entered=True)
            for name in set(self._active_regions) - set(names):
                self._emit(t, "region", region=name, entered=False)
            self._active_regions = names
        for change in self.noise_tracker.update(t, pose.x, pose.y, leg=self.route_index):
            self._emit(t, "noise", **change)
        self._noise_active = self.noise_tracker.sigma_factor(t) > 0.0
        comms = None
        if self.config.weak_comms:
            for r in inside:
                if r.kind == "weak_comms":
                    comms = {"latency_ms": float(r.latency_ms), "jitter_ms": float(r.jitter_ms),
                             "drop_rate": float(r.drop_rate)}
                    break
        if (comms is None) != (self._comms_params is None):
            self._emit(t, "comms", degraded=comms is not None, **(comms or {}))
        self._comms_params = comms
        task_regions = {r.name: str(r.task) for r in inside if r.kind == "secondary_task"}
        prompt = self.tasks.on_regions(t, task_regions)
        if prompt is not None:
            self._emit(t, "task_prompt", **prompt.to_dict())

    def _check_route(self, t: float) -> None:
        if self.completed or self.route_index >= len(self.route):
            return
        wp = self.arena.scenario.waypoints[self.route[self.route_index]]
        pose = self.body.state.pose
        if math.hypot(wp.x - pose.x, wp.y - pose.y) <= self.config.waypoint_radius_m:
            self.waypoint_times.append(t)
            self._emit(t, "waypoint_reached", waypoint=self.route[self.route_index],
                       index=self.route_index)
            self.route_index += 1
            if self.route_index >= len(self.route):
                self.completed = True
                self._emit(t, "trial_end", completed=True, reason="route completed")

    def _track_localisation(self, truth: Pose2D) -> None:
        err = math.hypot(self._estimate.x - truth.x, self._estimate.y - truth.y)
        self._loc_err_sum += err
        self._loc_err_n += 1
        self._loc_err_max = max(self._loc_err_max, err)

    # -- outputs ------------------------------------------------------------------------------
    @property
    def ended(self) -> bool:
        """True once the route is completed or the time limit is reached."""
        return self.completed or self._ended

    @property
    def next_waypoint(self) -> str | None:
        return self.route[self.route_index] if self.route_index < len(self.route) else None

    def snapshot(self) -> TrialState:
        st = self.body.state
        d = self._decision
        return TrialState(
            tick=self.clock.tick, t=self.clock.t, pose=st.pose, pose_estimate=self._estimate,
            velocity=Twist2D(st.v, st.w), cmd=self._cmd, expert_cmd=self._expert_cmd,
            loa=self.mux.loa.value, mode=self.mux.mode.value, goal=self._goal,
            goal_status=self._goal_status, path=self.autonomy.path if self.autonomy.path is not None
            else self.expert.path,
            path_version=self.autonomy.path_version + self.expert.path_version,
            scan=self._scan, error=self._error, error_ema=self._error_ema,
            switcher=None if d is None else decision_dict(d), collisions=self.body.collisions,
            in_contact=self.body.in_contact, active_regions=self._active_regions,
            noise_active=self._noise_active, comms=self._comms_params,
            route_index=self.route_index, completed=self.completed)

    def summary(self) -> dict[str, Any]:
        """Metrics of the trial so far (JSON-ready)."""
        legs = [round(b - a, 6) for a, b in zip(self.waypoint_times, self.waypoint_times[1:],
                                                  strict=False)]
        n = max(self._loc_err_n, 1)
        return {
            "arena": self.arena.name,
            "mode": self.mux.mode.value,
            "switcher": self.config.switcher,
            "seed": self.seed,
            "completed": self.completed,
            "sim_time_s": round(self.clock.t, 6),
            "collisions": self.body.collisions,
            "path_length_m": round(self.path_length_m, 4),
            "leg_times_s": legs,
            "waypoint_times_s": [round(x, 6) for x in self.waypoint_times],
            "localisation_error_m": {"mean": round(self._loc_err_sum / n, 4),
                                     "max": round(self._loc_err_max, 4)},
            "loa_switches": dict(self.loa_switches),
            "time_in_loa_s": {k: round(v, 6) for k, v in self.time_in_loa_s.items()},
            "secondary_tasks": [{"id": p.id, "kind": p.kind, "t_start": p.t_start,
                                 "t_end": p.t_end} for p in self.tasks.history],
        }
