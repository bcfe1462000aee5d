"""A simulated human operator: drives, does secondary tasks, switches LOA and reacts to the switcher
like a person would, parameterised by :class:`~ocu_server.operators.params.OperatorParams`.

It drives a Trial only through :class:`~ocu_server.trial.types.OperatorInput` and sees only what
an OCU shows: the arena's static map (given at the start), the robot in the camera (the true pose,
delayed by the reaction time), the laser scan (standing in for the camera image, for obstacles
not on the map), the LOA, the goal status and the events (prompts, LOA changes, alerts).

Behaviour, per tick (see ``docs/operators.md``):

- **goals**: clicks each route waypoint as the goal (the expert needs it); clicks it again
  ``reclick_delay_s`` after it was aborted or cancelled;
- **teleoperation**: pure pursuit along the shortest safe path on its *private* map (the static
  map plus the unmapped obstacles it has seen), cruise speed slowed in turns and when something
  is close ahead, correlated steering noise, reaction delay;
- **attention**: a secondary-task prompt starts a series of cards (time per card from the
  mental-rotation law of :mod:`~ocu_server.operators.task_model`); the person lets go of the
  stick (or drives degraded) until the series is answered, then needs a resumption lag;
- **switching** (every mode that permits it, ``hi`` and ``mi`` alike): goes to its preferred
  LOA, delegates to autonomy for the task, notices autonomy trouble (stall, reversing, slow
  progress, aborted goal) after a delay that grows with the task load and takes over, returns
  to the preferred LOA once the reason is gone;
- **compliance** (where a switcher acts): keeps a switcher switch that agrees with what its own
  rules choose at that moment, else reverts it after a delay (no probabilities);
- **exploration**: now and then drives a short detour to a point off the path and looks around.

All randomness comes from the generator passed in (split into one stream per aspect, so that
changing e.g. the detour rate does not change the steering noise).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import numpy.typing as npt

from ocu_server.arena import Arena
from ocu_server.geometry import Pose2D, Twist2D, wrap_angle
from ocu_server.intent.availability import OperatorStateSample
from ocu_server.operators import kernels
from ocu_server.operators.base import route_goal, same_goal
from ocu_server.operators.params import OperatorParams
from ocu_server.operators.perception import Planners, PrivateMap, path_length
from ocu_server.operators.task_model import MIN_CARD_S, card_angle_deg, card_time_s, judge
from ocu_server.sim import libm
from ocu_server.switching import Loa, policy_for
from ocu_server.tasks.mental_rotation import CHOICES, card_truth
from ocu_server.trial.types import Event, OperatorInput, ScanSnapshot, TrialState

F64Array = npt.NDArray[np.float64]

TELEOP, AUTO, STOP = Loa.TELEOPERATION.value, Loa.AUTONOMY.value, Loa.STOP.value
_FRONT_X_M = 0.22        # the robot's front edge, base frame (m)
_HALF_WIDTH_M = 0.28     # half the footprint width (0.21) plus a person's margin (m)
_DETOUR_REACHED_M = 0.35
_LOOK_W = 0.4            # turn rate while looking around at a detour point (rad/s)
_NUDGE_HALF_M = 0.32     # half width of the strip ahead the person keeps clear (m)
_AWAY_W = 0.5           # largest turn rate of nudging away from a close obstacle (rad/s)
_TURN_GAIN = 1.5         # turn rate per heading error when turning on the spot (1/s)
_MIN_LOOKAHEAD_M = 0.25
_TIGHT_LOOK_PTS = 20     # path points (~1 m) checked for clearance ahead
_BACKUP_S = 1.0          # after a bump the person backs up this long (s)
_BACKUP_V = -0.1         # ... at this speed (m/s)
_PERCEPT_KEEP_S = 8.0    # longest reaction delay kept in the perception buffer (s)


@dataclass
class _Task:
    """A secondary-task series in progress (simulated times, s)."""

    id: str
    kind: str
    t_prompt: float
    t_work: float                 # when work on the items starts
    item_s: list[float]           # undisturbed time each item needs (s)
    truths: list[str | None]      # the correct answer per item, where the prompt shows it
    per_item: bool                # the prompt has content: answer item by item
    choices: tuple[str, ...] = ("same", "different")
    done_s: float = 0.0           # time spent on the current item so far
    responses: list[str] = field(default_factory=list)


@dataclass
class _Detour:
    """A deliberate detour to a point off the path."""

    x: float
    y: float
    t_start: float
    t_reached: float | None = None


@dataclass
class _Pending:
    """An LOA button press the person is about to make."""

    t_due: float
    loa: str
    reason: str


@dataclass
class HumanStats:
    """What the person did (for tests and reports)."""

    loa_requests: list[tuple[float, str, str]] = field(default_factory=list)
    emics_switches: int = 0
    emics_reverted: int = 0
    detours: int = 0
    tasks_answered: int = 0
    card_errors: int = 0
    obstacle_replans: int = 0


class HumanOperator:
    """A simulated person at the OCU. See the module docstring."""

    name = "human"

    def __init__(self, arena: Arena, params: OperatorParams, rng: np.random.Generator) -> None:
        self.arena = arena
        self.params = params
        streams = rng.spawn(7)
        (self._rng_steer, self._rng_task, self._rng_switch, self._rng_notice,
         self._rng_comply, self._rng_explore, self._rng_spont) = streams
        kernels.warm_up()
        tp = params.teleop
        self.private_map = PrivateMap(arena.static_map, tp.view_range_m, tp.view_half_angle_rad,
                                      tp.confirm_scans)
        self.planners = Planners(self.private_map.map)
        self._static_planners: Planners | None = None
        self.stats = HumanStats()

        self._seen: deque[TrialState] = deque()
        self._last_t: float | None = None
        self._noise = 0.0
        self._path: F64Array | None = None
        self._path_key: tuple[str, float, float] | None = None
        self._path_t = -math.inf
        self._goal_sent: Pose2D | None = None
        self._click_t = -math.inf

        self._task: _Task | None = None
        self._drive_in_task = params.attention.drive_during_task
        self._detour: _Detour | None = None
        self._pending: _Pending | None = None
        self._loa_since = 0.0
        self._return_at: float | None = None
        self._trouble_since: float | None = None
        self._notice_after = 0.0
        self._stall_since: float | None = None
        self._reverse_since: float | None = None
        self._progress: deque[tuple[float, float]] = deque()
        self._progress_goal: Pose2D | None = None
        self._last_progress_t = -math.inf
        self._started = False
        self._backup_until = -math.inf
        self._back_at = -math.inf         # end of the resumption lag after a task (s)
        self._focus_sent: str | None = None  # the attention last reported (operator_state)
        self._trouble_seen_t = -math.inf  # last time the person saw a reason to stay (s)
        self._handback_wait = 0.0
        self._unmapped_cache: tuple[ScanSnapshot, tuple[F64Array, F64Array] | None] | None = None
        self._clearance_cache: tuple[F64Array, int, object, float] | None = None
        self._offsets_cache: tuple[tuple[float, int], F64Array] | None = None
        self._compiled_trig = libm.compiled_trig_is_numpy()

    # -- the Operator protocol ---------------------------------------------------------------
    def act(self, state: TrialState, events: list[Event]) -> OperatorInput:
        t = state.t
        dt = 0.05 if self._last_t is None else max(t - self._last_t, 1e-3)
        self._last_t = t
        if not self._started:
            self._start(state)
        self._handle_events(state, events)
        goal = self._click_goal(state)
        answer = self._work_on_task(state, dt)
        if self.private_map.observe(state.scan, state.noise_active):
            self.planners.rebuild(self.private_map.map)
            self._path_key = None
            self.stats.obstacle_replans += 1
        self._track_progress(state)
        loa = self._decide_loa(state, dt)
        teleop = self._drive(state, dt)
        return OperatorInput(teleop=teleop, goal=goal, loa=loa, task_answer=answer,
                             operator_state=self._attention_sample(t))

    def _attention_sample(self, t: float) -> OperatorStateSample | None:
        """Where this operator's attention is (the switchers' operator-state input, as the
        browser reports a person's): on the secondary task from when work on it starts until
        the resumption lag after it is done, else on the OCU (watching: idle 0 s, an
        assumption). Sent when it changes (the Trial keeps the latest sample)."""
        task = self._task
        on_task = (task is not None and t >= task.t_work) or t < self._back_at
        focus: Literal["ocu", "task"] = "task" if on_task else "ocu"
        if focus == self._focus_sent:
            return None
        self._focus_sent = focus
        return OperatorStateSample(focus=focus, visible=True, idle_s=0.0, source="simulated")

    # -- setup and events --------------------------------------------------------------------
    def _start(self, state: TrialState) -> None:
        self._started = True
        self._loa_since = state.t
        if state.loa != self.params.switching.preferred_loa:
            self._return_at = state.t + self.params.switching.initial_switch_s

    def _can_request(self, state: TrialState, loa: str) -> bool:
        return Loa(loa) in policy_for(state.mode).operator_loas

    def _can_switch(self, state: TrialState) -> bool:
        """Whether the mode lets the person choose between teleoperation and autonomy."""
        ops = policy_for(state.mode).operator_loas
        return Loa.TELEOPERATION in ops and Loa.AUTONOMY in ops

    def _draw(self, rng: np.random.Generator, mean: float, sd: float, low: float = 0.0) -> float:
        return max(low, mean + sd * float(rng.standard_normal()))

    def _handback_delay(self) -> float:
        mean = self.params.switching.handback_after_s
        return float(self._rng_switch.gamma(4.0, mean / 4.0)) if mean > 0.0 else 0.0

    def _load(self) -> float:
        """Secondary-task load in [0, 1]: 1 while working on a task, else 0."""
        return 1.0 if self._task is not None else 0.0

    def _wants(self, state: TrialState) -> str:
        """The LOA this person's own decision rules choose now (used to judge a switcher's
        switch, whose alarm makes them look at the OCU): autonomy while busy with a task,
        teleoperation while on a detour or seeing trouble (a degraded scan, trouble already
        noticed), else the preferred LOA."""
        sw = self.params.switching
        if self._task is not None:
            return AUTO  # busy: autonomy is what lets them do the task
        if self._detour is not None or self._detour_recent(state.t):
            return TELEOP
        if state.noise_active or (self._trouble_since is not None
                                  and state.t - self._trouble_since >= self._notice_after):
            return TELEOP  # the alert made them look: they see the degraded scan / the trouble
        return sw.preferred_loa

    def _handle_events(self, state: TrialState, events: list[Event]) -> None:
        sw = self.params.switching
        for ev in events:
            if ev.type == "task_prompt" and self._task is None:
                self._begin_task(state, ev)
            elif ev.type == "loa_changed":
                self._on_loa_changed(state, ev)
            elif (ev.type == "loa_refused" and ev.data.get("initiator") == "operator"
                  and self._pending is not None):
                self._pending = None
            elif ev.type == "goal_status" and ev.data.get("status") == "active":
                self._progress.clear()
        if state.loa == STOP and self._pending is None and self._can_request(state, TELEOP):
            self._pending = _Pending(state.t + self._draw(self._rng_notice, sw.notice_delay_s,
                                                          sw.notice_delay_sd_s), TELEOP, "stopped")

    def _on_loa_changed(self, state: TrialState, ev: Event) -> None:
        sw, co = self.params.switching, self.params.compliance
        new, previous = str(ev.data.get("new")), str(ev.data.get("previous"))
        wanted = self._wants(state)  # judged before this change resets the trouble watch
        self._loa_since = ev.t
        self._progress.clear()
        self._trouble_since = None
        self._stall_since = self._reverse_since = None
        if self._pending is not None and self._pending.loa == new:
            self._pending = None
        self._return_at = None
        if new != sw.preferred_loa and new != STOP:
            self._return_at = ev.t  # returns once the reason is gone (see _decide_loa)
            self._handback_wait = self._handback_delay()
        if new == AUTO and self._detour is not None:
            self._detour = None  # the robot drives itself now: the detour is abandoned
            self._last_detour_end = ev.t
        if ev.data.get("initiator") != "emics":
            return
        self.stats.emics_switches += 1
        if not self._can_switch(state) or previous == STOP:
            return
        if new == wanted or previous != wanted:
            return  # agrees with the person's own choice (or reverting would not give it)
        delay = self._draw(self._rng_comply, co.revert_delay_s, co.revert_delay_sd_s)
        self._pending = _Pending(ev.t + delay, previous, "revert")
        self._return_at = None
        self.stats.emics_reverted += 1

    def _detour_recent(self, t: float) -> bool:
        return self._last_detour_end is not None and t - self._last_detour_end < 5.0

    _last_detour_end: float | None = None

    # -- goals -------------------------------------------------------------------------------
    def _click_goal(self, state: TrialState) -> Pose2D | None:
        target = route_goal(self.arena, state)
        if target is None:
            return None
        if not same_goal(target, self._goal_sent):
            self._goal_sent, self._click_t = target, state.t
            self._progress.clear()
            return target
        if (state.goal_status in ("aborted", "cancelled", "succeeded")
                and state.t - self._click_t >= self.params.reclick_delay_s):
            self._click_t = state.t
            return target
        return None

    # -- the secondary task ------------------------------------------------------------------
    def _begin_task(self, state: TrialState, ev: Event) -> None:
        at, sw = self.params.attention, self.params.switching
        content = ev.data.get("content")
        kind = str(ev.data.get("kind", ""))
        n = at.items_per_series
        truths: list[str | None] = [None] * n
        angles: list[float | None] = [None] * n
        per_item = isinstance(content, dict)
        if per_item and kind == "mental_rotation":
            cards = list(content.get("cards", []))  # type: ignore[union-attr]
            truths = [card_truth(c) for c in cards]
            angles = [card_angle_deg(c) for c in cards]
            n = len(cards)
        elif per_item:
            n = int(ev.data.get("n_items", 1))
            truths = [None] * n
        if kind == "floor_plan":  # one form: its items (marks) take floor_plan_item_s each
            base = at.model_copy(update={"card_base_s": at.floor_plan_item_s,
                                         "card_response_s": 0.0})
            form_s = sum(card_time_s(base, 0.0, self._rng_task) for _ in range(max(n, 1)))
            cards_s = [form_s / max(n, 1)] * n
        else:
            cards_s = [card_time_s(at, a, self._rng_task) for a in angles]
        choices = tuple(str(c) for c in ev.data.get("choices") or CHOICES)
        start = at.start_delay_s
        delegate = sw.delegate_for_tasks and self._can_switch(state) and state.loa == TELEOP
        if delegate:
            start = max(start, sw.delegate_delay_s)
            if self._pending is None or self._pending.reason != "revert":
                self._pending = _Pending(ev.t + sw.delegate_delay_s, AUTO, "task")
        self._task = _Task(str(ev.data["id"]), kind, ev.t, ev.t + start,
                           [max(float(x), MIN_CARD_S) for x in cards_s], truths,
                           per_item, choices if len(choices) >= 2 else CHOICES)
        self._drive_in_task = at.drive_during_task
        self._detour = None

    def _respond(self, task: _Task) -> str:
        """This person's judgement of the current item (wrong with the error rate)."""
        truth = task.truths[len(task.responses)]
        if truth is None:
            truth = task.choices[int(self._rng_task.integers(2))]
        answer = judge(self.params.attention, truth, task.choices, self._rng_task)
        if answer != truth:
            self.stats.card_errors += 1
        return answer

    def _work_on_task(self, state: TrialState, dt: float) -> dict[str, object] | None:
        task = self._task
        if task is None or state.t < task.t_work:
            return None
        at = self.params.attention
        driving = state.loa == TELEOP and self._drive_in_task and abs(state.velocity.v) > 0.02
        task.done_s += dt / (at.dual_task_time_factor if driving else 1.0)
        i = len(task.responses)
        if task.done_s < task.item_s[i] - 1e-9:
            return None
        task.done_s -= task.item_s[i]
        task.responses.append(self._respond(task))
        last = len(task.responses) >= len(task.item_s)
        answer: dict[str, object] | None = None
        if task.per_item and task.kind == "mental_rotation":
            answer = {"id": task.id, "item": i, "response": task.responses[-1]}
        elif task.per_item and last:
            answer = {"id": task.id, "victims": [], "hazards": [], "path": []} \
                if task.kind == "floor_plan" else {"id": task.id, "answer": task.responses[-1]}
        elif last:
            answer = {"id": task.id, "responses": list(task.responses)}
        if last:
            self._end_task(state)
        return answer

    def _end_task(self, state: TrialState) -> None:
        self._task = None
        self.stats.tasks_answered += 1
        sw = self.params.switching
        # resumption lag: back on the robot (stick, decisions) only after re-reading the scene
        self._back_at = state.t + self.params.attention.resumption_lag_s
        if (self._can_switch(state) and state.loa != sw.preferred_loa and state.loa != STOP
                and (self._pending is None or self._pending.reason != "revert")):
            self._return_at = None
            self._pending = _Pending(self._back_at + sw.resume_delay_s, sw.preferred_loa,
                                     "task done")

    # -- noticing autonomy trouble -----------------------------------------------------------
    def _track_progress(self, state: TrialState) -> None:
        """Every second, how far (along the private map's path) the robot is from the goal."""
        goal = route_goal(self.arena, state)
        if goal is None or state.t - self._last_progress_t < 1.0 - 1e-9:
            return
        self._last_progress_t = state.t
        if not same_goal(goal, self._progress_goal):
            self._progress.clear()
            self._progress_goal = goal
        p = state.pose
        remaining = path_length(self.planners.plan("route", p.x, p.y, goal.x, goal.y))
        self._progress.append((state.t, remaining))
        window = self.params.switching.progress_window_s
        while len(self._progress) > 1 and state.t - self._progress[1][0] >= window - 1e-9:
            self._progress.popleft()

    def _autonomy_trouble(self, state: TrialState) -> bool:
        sw = self.params.switching
        t, v, w = state.t, state.velocity.v, state.velocity.w
        if state.goal_status == "aborted":
            return True
        if state.goal_status != "active":
            self._stall_since = self._reverse_since = None
            return False
        stalled = abs(v) < sw.stall_speed_mps and abs(w) < 0.1
        self._stall_since = (self._stall_since if self._stall_since is not None else t
                             ) if stalled else None
        self._reverse_since = (self._reverse_since if self._reverse_since is not None else t
                               ) if v < -0.02 else None
        if self._stall_since is not None and t - self._stall_since >= sw.stall_time_s:
            return True
        if self._reverse_since is not None and t - self._reverse_since >= sw.reverse_time_s:
            return True
        if len(self._progress) >= 2:
            (t0, l0), (t1, l1) = self._progress[0], self._progress[-1]
            span = t1 - t0
            if (span >= sw.progress_window_s - 1.0 - 1e-9 and math.isfinite(l0)
                    and math.isfinite(l1) and (l0 - l1) / span < sw.slow_progress_mps
                    and l1 > 1.0):
                return True
        return False

    # -- LOA decisions -----------------------------------------------------------------------
    def _decide_loa(self, state: TrialState, dt: float) -> str | None:
        t = state.t
        sw = self.params.switching
        if not self._can_switch(state):
            return None
        busy = self._task is not None
        if state.loa == AUTO:
            if self._autonomy_trouble(state):
                if self._trouble_since is None:
                    self._trouble_since = t
                    factor = 1.0 + (self.params.attention.monitor_factor - 1.0) * self._load()
                    self._notice_after = factor * self._draw(self._rng_notice, sw.notice_delay_s,
                                                             sw.notice_delay_sd_s)
                if (t - self._trouble_since >= self._notice_after
                        and (self._pending is None or self._pending.loa != TELEOP)):
                    self._pending = _Pending(t, TELEOP, "trouble")
                    if busy:
                        self._drive_in_task = True  # takes the stick while still on the task
            else:
                self._trouble_since = None
        if state.noise_active or busy or self._trouble_since is not None or state.in_contact:
            self._trouble_seen_t = t  # a reason to stay where they are (hand-back waits)
        if self._pending is None and not busy and state.loa in (TELEOP, AUTO):
            dwell_ok = t - self._loa_since >= sw.min_dwell_s
            ret = self._return_at if self._return_at is not None else -math.inf
            clear_since = max(self._trouble_seen_t, ret, self._back_at)
            if (self._return_at is not None and t - clear_since >= self._handback_wait
                    and dwell_ok and state.loa != sw.preferred_loa and self._detour is None):
                self._pending = _Pending(t, sw.preferred_loa, "preferred")
            elif (dwell_ok and sw.switch_rate_per_min > 0.0 and self._detour is None
                  and state.goal_status == "active"
                  and float(self._rng_spont.random()) < sw.switch_rate_per_min / 60.0 * dt):
                other = AUTO if state.loa == TELEOP else TELEOP
                self._pending = _Pending(t, other, "spontaneous")
        pend = self._pending
        if pend is None or t < pend.t_due - 1e-9:
            return None
        self._pending = None
        if pend.loa == state.loa or not self._can_request(state, pend.loa):
            return None
        self.stats.loa_requests.append((t, pend.loa, pend.reason))
        return pend.loa

    # -- driving -----------------------------------------------------------------------------
    def _perceive(self, state: TrialState, delay: float) -> TrialState:
        """The newest state at least ``delay`` old (the reaction time)."""
        seen = self._seen
        seen.append(state)
        while len(seen) > 1 and state.t - seen[1].t >= _PERCEPT_KEEP_S:
            seen.popleft()
        # the newest state old enough: states are in time order and ``state.t - s.t`` falls
        # as ``s.t`` grows, so the test (unchanged) is monotone and a bisection finds it
        limit = delay - 1e-9
        if state.t - seen[0].t < limit:
            return seen[0]
        lo, hi = 0, len(seen) - 1  # seen[lo] passes; find the last index that does
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if state.t - seen[mid].t >= limit:
                lo = mid
            else:
                hi = mid - 1
        return seen[lo]

    def _drive(self, state: TrialState, dt: float) -> Twist2D | None:
        tp, at = self.params.teleop, self.params.attention
        in_task = self._task is not None
        factor_r = at.dual_task_reaction_factor if in_task else 1.0
        seen = self._perceive(state, min(tp.reaction_time_s * factor_r, _PERCEPT_KEEP_S - 0.1))
        k = dt / tp.steering_noise_tau_s
        sigma = tp.steering_noise * (at.dual_task_noise_factor if in_task else 1.0)
        self._noise += -k * self._noise + sigma * math.sqrt(2.0 * k) * float(
            self._rng_steer.standard_normal())
        if state.loa != TELEOP:
            return None
        if in_task and not self._drive_in_task:
            return Twist2D(0.0, 0.0)  # hands off the stick while doing the cards
        if state.t < self._back_at - 1e-9:
            return Twist2D(0.0, 0.0)  # resumption lag: not yet back on the robot
        goal = route_goal(self.arena, state)
        if goal is None:
            return Twist2D(0.0, 0.0)
        if state.in_contact and state.t >= self._backup_until + _BACKUP_S:
            self._backup_until = state.t + _BACKUP_S  # bumped into something: back off
        if state.t < self._backup_until:
            return Twist2D(_BACKUP_V, 0.0)
        self._maybe_start_detour(state, goal, dt)
        target, purpose = (goal, "route")
        if self._detour is not None:
            d = self._detour
            if d.t_reached is None and math.hypot(d.x - seen.pose.x,
                                                  d.y - seen.pose.y) < _DETOUR_REACHED_M:
                d.t_reached = state.t
            ex = self.params.exploration
            if ((d.t_reached is not None and state.t - d.t_reached >= ex.dwell_s)
                    or state.t - d.t_start >= ex.max_detour_s):
                self._detour = None
                self._last_detour_end = state.t
            elif d.t_reached is not None:
                return Twist2D(0.0, _LOOK_W if (state.t - d.t_reached) % 4.0 < 2.0 else -_LOOK_W)
            else:
                target, purpose = Pose2D(d.x, d.y), "detour"
        speed = tp.speed_mps * (at.dual_task_speed_factor if in_task else 1.0)
        return self._steer(seen, target, purpose, speed, state.noise_active)

    def _plan(self, purpose: str, pose: Pose2D, target: Pose2D, t: float) -> F64Array | None:
        key = (purpose, target.x, target.y)
        if (self._path is None or self._path_key != key
                or t - self._path_t >= self.params.teleop.replan_period_s - 1e-9):
            path = self.planners.plan(purpose, pose.x, pose.y, target.x, target.y)
            if path is None:
                # the obstacles it has seen close the way on its mental map: fall back to the
                # map as drawn and let caution and the camera get it through
                if self._static_planners is None:
                    self._static_planners = Planners(self.arena.static_map)
                path = self._static_planners.plan(purpose, pose.x, pose.y, target.x, target.y)
            self._path, self._path_key, self._path_t = path, key, t
        return self._path

    def _steer(self, seen: TrialState, target: Pose2D, purpose: str, speed: float,
               degraded_scan: bool) -> Twist2D:
        tp = self.params.teleop
        pose = seen.pose
        path = self._plan(purpose, pose, target, seen.t)
        lookahead, v_cap = tp.lookahead_m, speed
        if path is None or len(path) == 0:
            px, py = target.x, target.y
        else:
            # the nearest path point, then the first at the look-ahead distance beyond it
            # (compiled: the same hypot and the same first-index rules as np.argmin and
            # np.nonzero; the numpy form is ``_pursuit_numpy``)
            i0 = kernels.nearest_index(path, pose.x, pose.y)
            # in tight places the person aims closer and drives slower (no corner cutting)
            clearance = self._near_clearance(path, i0)
            lookahead = min(tp.lookahead_m, max(_MIN_LOOKAHEAD_M, clearance - 0.1))
            v_cap = speed * min(1.0, max(0.35, (clearance - _HALF_WIDTH_M + 0.07) / 0.15))
            k = kernels.first_at_least(path, pose.x, pose.y, i0, lookahead)
            px, py = path[k] if k >= 0 else path[-1]
        alpha = wrap_angle(math.atan2(py - pose.y, px - pose.x) - pose.theta)
        if abs(alpha) > tp.turn_in_place_rad:
            # turning on the spot, easing off as the heading comes round (the person sees the
            # view swing with their reaction delay)
            w = max(-tp.max_turn_rate, min(tp.max_turn_rate, _TURN_GAIN * alpha)) + self._noise
            return Twist2D(0.0, max(-tp.max_turn_rate, min(tp.max_turn_rate, w)))
        dist = math.hypot(target.x - pose.x, target.y - pose.y)
        v = v_cap * max(tp.min_turn_speed_frac, math.cos(alpha)) * min(1.0, 0.4 + dist)
        s = abs(math.sin(alpha))
        if s > 1e-6:  # slow down so that the turn needed stays within the person's turn rate
            v = min(v, tp.max_turn_rate * lookahead / (2.0 * s))
        w = 2.0 * v * math.sin(alpha) / lookahead + self._noise
        if not degraded_scan:
            slow, away = self._caution(seen, tp.caution_distance_m, tp.stop_distance_m)
            v *= slow
            w += away
        return Twist2D(v, max(-tp.max_turn_rate, min(tp.max_turn_rate, w)))

    def _near_clearance(self, path: F64Array, i0: int) -> float:
        """The smallest clearance (m) of the path's ``_TIGHT_LOOK_PTS`` points from ``i0`` on the
        person's map; kept while the path, ``i0`` and the map's costmap stay the same."""
        costmap = self.planners.costmap
        c = self._clearance_cache
        if c is not None and c[0] is path and c[1] == i0 and c[2] is costmap:
            return c[3]
        dist = costmap.distance
        if dist is None:
            clearance = math.inf
        else:  # compiled Planners.clearance_at + np.min (``_near_clearance_numpy``)
            clearance = kernels.min_clearance(dist, costmap.origin_x, costmap.origin_y,
                                              costmap.resolution, path, i0, _TIGHT_LOOK_PTS)
        self._clearance_cache = (path, i0, costmap, clearance)
        return clearance

    def _near_clearance_numpy(self, path: F64Array, i0: int) -> float:
        """The numpy reference of :meth:`_near_clearance` (uncached)."""
        near = path[i0:i0 + _TIGHT_LOOK_PTS]
        return float(np.min(self.planners.clearance_at(near[:, 0], near[:, 1])))

    @staticmethod
    def _pursuit_numpy(path: F64Array, x: float, y: float, lookahead: float
                       ) -> tuple[int, int]:
        """The numpy reference of the nearest / look-ahead indices in :meth:`_steer`
        (look-ahead -1 if no point is that far)."""
        d = np.hypot(path[:, 0] - x, path[:, 1] - y)
        i0 = int(np.argmin(d))
        ahead = np.nonzero(d[i0:] >= lookahead)[0]
        return i0, (i0 + int(ahead[0]) if len(ahead) else -1)

    def _caution(self, seen: TrialState, caution: float, stop: float) -> tuple[float, float]:
        """What the person does about unmapped things close ahead (seen in the camera; the scan
        stands in for it): (speed factor 0..1: 1 beyond ``caution`` m, 0 nearer than ``stop`` m;
        turn rate away from the nearest thing beside the robot's way, rad/s)."""
        scan = seen.scan
        if scan is None or caution <= stop:
            return 1.0, 0.0
        p = seen.pose
        pts = self._unmapped_points(scan)
        if pts is None:
            return 1.0, 0.0
        dx, dy = pts[0] - p.x, pts[1] - p.y
        c, s = math.cos(p.theta), math.sin(p.theta)
        x = c * dx + s * dy
        y = -s * dx + c * dy
        slow = 1.0
        ahead = (x > _FRONT_X_M) & (np.abs(y) < _HALF_WIDTH_M)
        if ahead.any():
            gap = float(np.min(x[ahead])) - _FRONT_X_M
            slow = min(1.0, max(0.0, (gap - stop) / (caution - stop)))
        # nudging away from what is just beside the robot's way ahead (left vs right)
        near = (x > _FRONT_X_M) & (x < _FRONT_X_M + caution) & (np.abs(y) < _NUDGE_HALF_M)
        if not near.any():
            return slow, 0.0
        strength = 1.0 - (x[near] - _FRONT_X_M) / caution
        left = y[near] > 0.0
        s_left = float(strength[left].max()) if left.any() else 0.0
        s_right = float(strength[~left].max()) if (~left).any() else 0.0
        return slow, -_AWAY_W * (s_left - s_right)

    def _unmapped_points(self, scan: ScanSnapshot) -> tuple[F64Array, F64Array] | None:
        """The world points (x, y arrays, m) of ``scan``'s returns that the static map does not
        show, None if there are none. A function of the scan alone (the static map does not
        change), kept for the latest scan: the person looks at each scan on several ticks
        (the laser runs slower than the tick, the reaction delay repeats the seen state)."""
        cached = self._unmapped_cache
        if cached is not None and cached[0] is scan:
            return cached[1]
        r = scan.ranges
        lp = scan.laser_pose
        # scan points in the world; only what the map does not show (the person knows the
        # walls and plans around them): compiled, ``_unmapped_points_numpy`` the reference
        pm = self.private_map
        sm = pm.static_map
        if self._compiled_trig:  # the same angles and bits, the sines and cosines compiled
            wx, wy = kernels.unmapped_points_trig(
                np.ascontiguousarray(r), lp.theta + scan.angle_min, scan.angle_increment, lp.x,
                lp.y, scan.range_max - 1e-6, pm.clearance, sm.origin_x, sm.origin_y,
                sm.resolution, pm.wall_margin)
        else:
            a = lp.theta + scan.angle_min + self._beam_offsets(scan.angle_increment, r.shape[0])
            wx, wy = kernels.unmapped_points(r, np.cos(a), np.sin(a), lp.x, lp.y,
                                             scan.range_max - 1e-6, pm.clearance, sm.origin_x,
                                             sm.origin_y, sm.resolution, pm.wall_margin)
        pts = (wx, wy) if wx.shape[0] else None
        self._unmapped_cache = (scan, pts)
        return pts

    def _beam_offsets(self, increment: float, n: int) -> F64Array:
        """``increment * arange(n)`` (rad), kept per (increment, n)."""
        cached = self._offsets_cache
        if cached is None or cached[0] != (increment, n):
            offsets = np.asarray(increment * np.arange(n), dtype=np.float64)
            cached = self._offsets_cache = ((increment, n), offsets)
        return cached[1]

    def _unmapped_points_numpy(self, scan: ScanSnapshot) -> tuple[F64Array, F64Array] | None:
        """The numpy reference of :meth:`_unmapped_points` (uncached)."""
        r = scan.ranges
        lp = scan.laser_pose
        a = lp.theta + scan.angle_min + scan.angle_increment * np.arange(r.shape[0])
        wx, wy = lp.x + r * np.cos(a), lp.y + r * np.sin(a)
        keep = self.private_map.unmapped(wx, wy) & (r < scan.range_max - 1e-6)
        return (wx[keep], wy[keep]) if keep.any() else None

    # -- exploration -------------------------------------------------------------------------
    def _maybe_start_detour(self, state: TrialState, goal: Pose2D, dt: float) -> None:
        ex = self.params.exploration
        if (self._detour is not None or ex.detour_rate_per_min <= 0.0
                or self._task is not None or state.goal_status != "active"):
            return
        if float(self._rng_explore.random()) >= ex.detour_rate_per_min / 60.0 * dt:
            return
        p = state.pose
        if math.hypot(goal.x - p.x, goal.y - p.y) < 2.0:
            return
        route = self.planners.plan("route", p.x, p.y, goal.x, goal.y)
        if route is None:
            return
        rng = self._rng_explore
        n = 32
        dist = np.clip(np.abs(rng.normal(ex.detour_distance_m, 0.4 * ex.detour_distance_m, n)),
                       0.5, 3.0 * ex.detour_distance_m)
        bearing = p.theta + rng.uniform(-0.5 * math.pi, 0.5 * math.pi, n)
        cx, cy = p.x + dist * np.cos(bearing), p.y + dist * np.sin(bearing)
        ok = self.planners.cost_at(cx, cy) < 128
        if not ok.any():
            return
        off = np.min(np.hypot(cx[:, None] - route[None, :, 0], cy[:, None] - route[None, :, 1]),
                     axis=1)
        ok &= off >= ex.min_offset_m
        for i in np.nonzero(ok)[0]:
            path = self.planners.plan("detour", p.x, p.y, float(cx[i]), float(cy[i]))
            if path is not None and path_length(path) <= 2.5 * float(dist[i]) + 1.0:
                self._detour = _Detour(float(cx[i]), float(cy[i]), state.t)
                self.stats.detours += 1
                return
