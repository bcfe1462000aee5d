"""Replay a logged trial's switcher inputs through any switcher configuration.

What the live Trial feeds its switcher at simulation tick ``k`` (a switcher tick, ``k`` a
multiple of ``sim_rate_hz / rate_hz``; see ``Trial.step``):

- ``cmd_v``: the command of the PREVIOUS tick (``Trial._cmd`` before this tick's mux select) =
  the ``cmd_v`` of sample row ``tick == k`` (the state after step ``k - 1``); 0 at ``k = 0``.
  It already includes the effect of earlier LOA switches (zero on the change tick, the other
  agent's command afterwards), so a replay needs no robot model;
- ``expert_v``: the expert's command computed on this tick (the navigation step runs before the
  switcher on every switcher tick and nothing changes it later in the tick) = the ``expert_v``
  of sample row ``tick == k + 1``; NaN there (no expert command) means 0 m/s;
- ``goal_active``: on a switcher tick the expert has a command iff the goal is active, so
  ``goal_active = expert_v is not NaN`` in row ``k + 1``.

Row ``k`` is written with ``t = k / sim_rate_hz`` (s), the time the live switcher stamped its
``loa_changed`` event with (rounded to 1e-9 s like the Trial's events). This needs a sample
for EVERY simulation tick — the recorder's default (``sample_every = 1``); a log with gaps is
refused (:class:`ReplayError`).

:class:`TrialPlayback` replays what the robot and the OCU showed: per logged sample the true
and estimated pose (m, rad, world frame), the robot's latest recorded laser scan and the
global plan at that time (from the store's ``scans`` and ``plans``), for viewers and exports.

Speed (``run_switcher(..., keep_decisions=False)``, what ``fit`` calls once per trial and grid
point): the switcher's state machine and the fuzzy engine run as one compiled loop
(:func:`switch_times` -> :func:`ocu_server.switching.fuzzy_kernels.switch_ticks`: the same
arithmetic as ``FilteredSwitcher.update`` and ``FuzzyEngine.evaluate_detailed``, in the same
order, so the times are bit-identical — tested in ``tests/test_fuzzy_kernels.py``); the rule
base is parsed and lowered once per file, not per run. No navigation is re-run: the inputs
are the logged ones.

The switcher plugins (``ca``, ``hier``, ``nemics``) read more (open loop, like the rest):

- ``loa``: the LOA at the switcher stage of tick ``k``: the initial LOA with every logged
  ``loa_changed`` applied that happened earlier, or at tick ``k`` without a switcher decision
  (operator/system changes come from the inputs, before the switcher);
- ``availability_deg``: the raw attention value is logged (``operator_state`` events, on every
  change); the filter is re-run at the operator-state rate;
- ``intent_max``: BOIR is re-run on the logged pose estimates (row ``k + 1``) and goal clicks
  (``goal_status`` events) on the arena's static map (only when asked: it needs the arena);
- operator offers (``negotiation`` events ``phase: offer, by: operator``) and operator STOPs are
  fed to a negotiating switcher before its tick, as in the Trial.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from ocu_server.experiment.errors import StudyError
from ocu_server.switching import (
    Emics,
    EmicsConfig,
    Loa,
    SwitchDecision,
    ThresholdConfig,
    ThresholdSwitcher,
    fuzzy_kernels,
    fuzzy_lowered,
    policy_for,
)
from ocu_server.switching.fuzzy import SHIPPED_FLL
from ocu_server.switching.fuzzy_lowered import CompiledEngine, raise_for
from ocu_server.switching.switchers import (
    REGISTRY,
    CaConfig,
    HierConfig,
    NemicsConfig,
    SwitcherInput,
    build_switcher,
)

if TYPE_CHECKING:  # imported where used: a fit worker needs none of these (~1 s of imports)
    from ocu_server.experiment.scans import ScanRecord
    from ocu_server.experiment.store import Store, TrialLog
    from ocu_server.trial.config import TrialConfig

__all__ = [
    "PlaybackFrame",
    "ReplayError",
    "ReplayInputs",
    "ReplayResult",
    "SwitcherConfig",
    "TrialPlayback",
    "logged_switch_times",
    "needs_intent",
    "replay_inputs",
    "replay_trial",
    "run_switcher",
    "switch_times",
    "switcher_config_of",
]

SwitcherConfig = EmicsConfig | ThresholdConfig | CaConfig | HierConfig | NemicsConfig
F64 = npt.NDArray[np.float64]
I64 = npt.NDArray[np.int64]


class ReplayError(StudyError):
    """The log cannot be replayed (missing samples, incompatible rates)."""

    def __init__(self, message: str) -> None:
        super().__init__("replay", message)


@dataclass(frozen=True)
class ReplayInputs:
    """Per-simulation-tick switcher inputs of a trial: index ``k`` = tick ``k``.

    ``t`` (s), ``expert_v`` and ``cmd_v`` (m/s, as the switcher would see them at tick ``k``),
    ``goal_active``; ``sim_rate_hz`` of the trial."""

    t: F64
    expert_v: F64
    cmd_v: F64
    goal_active: npt.NDArray[np.bool_]
    sim_rate_hz: float
    nav_rate_hz: float
    #: plugin inputs per simulation tick (see the module docstring); None = not rebuilt
    loa: I64 | None = None
    availability_deg: F64 | None = None
    intent_max: F64 | None = None
    #: (tick, LOA name) of the operator's LOA requests (offers to a negotiating switcher)
    operator_requests: tuple[tuple[int, str], ...] = ()

    def at_rate(self, rate_hz: float) -> tuple[F64, F64, F64, npt.NDArray[np.bool_]]:
        """The inputs at the ticks of a switcher running at ``rate_hz`` (t, expert, cmd, goal)."""
        every = self.sim_rate_hz / rate_hz
        nav = self.sim_rate_hz / self.nav_rate_hz
        if abs(every - round(every)) > 1e-9 or round(every) % round(nav) != 0:
            raise ReplayError(f"switcher rate {rate_hz} Hz is not a sub-rate of the navigation "
                              f"rate {self.nav_rate_hz} Hz at {self.sim_rate_hz} Hz")
        sl = slice(0, None, round(every))
        return self.t[sl], self.expert_v[sl], self.cmd_v[sl], self.goal_active[sl]


@dataclass
class ReplayResult:
    """Predicted switch times (s, sim time) and every decision (one per switcher tick)."""

    predicted_switch_times: list[float]
    decisions: list[SwitchDecision] = field(default_factory=list)


def replay_inputs(log: TrialLog, intent: bool = False) -> ReplayInputs:
    """Rebuild the switcher's per-tick inputs from a trial log (see the module docstring);
    ``intent``: also re-run BOIR (needs the arena)."""
    from ocu_server.trial.config import TrialConfig

    cfg = TrialConfig.model_validate(log.trial.config or {})
    s = log.samples
    ticks = s["tick"]
    n = len(ticks)
    if n == 0:
        raise ReplayError(f"trial {log.trial.id} has no samples")
    if ticks[0] != 1 or np.any(np.diff(ticks) != 1):
        raise ReplayError(f"trial {log.trial.id}: samples are not one per simulation tick "
                          "(record with sample_every=1 to replay)")
    # Index k = simulation tick k = 0..n-1 (the step that produced sample row k + 1).
    cmd = np.concatenate(([0.0], s["cmd_v"][:-1]))
    expert_raw = s["expert_v"]
    goal = ~np.isnan(expert_raw)
    expert = np.where(goal, expert_raw, 0.0)
    t: F64 = np.round(np.concatenate(([0.0], s["t"][:-1])), 9).astype(np.float64)
    loa, requests = _loa_per_tick(log, cfg, t)
    return ReplayInputs(t, expert.astype(np.float64), cmd.astype(np.float64), goal,
                        cfg.sim_rate_hz, cfg.nav_rate_hz, loa=loa,
                        availability_deg=_availability_per_tick(log, cfg, t),
                        intent_max=_intent_per_tick(log, cfg, t) if intent else None,
                        operator_requests=requests)


def _tick_of(t_event: float, sim_rate_hz: float) -> int:
    return round(float(t_event) * sim_rate_hz)


def _loa_per_tick(log: TrialLog, cfg: TrialConfig, t: F64
                  ) -> tuple[I64, tuple[tuple[int, str], ...]]:
    n = len(t)
    initial = Loa(cfg.initial_loa) if cfg.initial_loa is not None else \
        policy_for(cfg.mode).initial_loa
    codes = np.full(n, initial.code, dtype=np.int64)
    requests: list[tuple[int, str]] = []
    for e in log.events:
        if e["type"] == "loa_changed":
            k = _tick_of(e["t"], cfg.sim_rate_hz)
            by_switcher = "decision" in e
            start = k + 1 if by_switcher else k
            if 0 <= start < n:
                codes[start:] = Loa(e["new"]).code
            if e.get("initiator") == "operator" and not by_switcher and e["new"] == "stop":
                requests.append((k, "stop"))
        elif e["type"] == "negotiation" and e.get("phase") in ("offer", "offer_lost") \
                and e.get("by") == "operator":
            requests.append((_tick_of(e["t"], cfg.sim_rate_hz), str(e["loa"])))
    requests.sort(key=lambda r: r[0])
    return codes, tuple(requests)


def _availability_per_tick(log: TrialLog, cfg: TrialConfig, t: F64) -> F64:
    from ocu_server.intent.availability import AvailabilityFilter

    oc = cfg.operator_state
    every = round(cfg.sim_rate_hz / oc.rate_hz)
    changes = sorted((_tick_of(e["t"], cfg.sim_rate_hz), float(e["raw_deg"]))
                     for e in log.events if e["type"] == "operator_state" and "raw_deg" in e)
    out = np.zeros(len(t))
    filt = AvailabilityFilter(oc.warmup_samples, oc.ema)
    raw, j, value = oc.attending_deg, 0, 0.0
    for k in range(len(t)):
        if k % every == 0:
            while j < len(changes) and changes[j][0] <= k:
                raw = changes[j][1]
                j += 1
            value = filt.update(raw)
        out[k] = value
    return out


def _intent_per_tick(log: TrialLog, cfg: TrialConfig, t: F64) -> F64:
    from ocu_server.arena import load_arena
    from ocu_server.geometry import Pose2D
    from ocu_server.intent.boir import Goal, IntentEstimator
    from ocu_server.nav.costmap import StaticCostmap

    arena = load_arena(log.trial.arena)
    sc = arena.scenario
    goals = [Goal(n, p.x, p.y) for n, p in sc.waypoints.items()]
    goals += [Goal(n, p.x, p.y) for n, p in sc.intent_goals.items() if n not in sc.waypoints]
    out = np.zeros(len(t))
    if not goals:
        return out
    est = IntentEstimator(goals, StaticCostmap.from_map(arena.static_map, cfg.expert.costmap),
                          cfg.intent)
    clicks = sorted((_tick_of(e["t"], cfg.sim_rate_hz), e["goal"]["x"], e["goal"]["y"])
                    for e in log.events if e["type"] == "goal_status" and e.get("goal")
                    and e.get("status") != "rejected")
    every = round(cfg.sim_rate_hz / cfg.intent.rate_hz)
    s = log.samples
    j, m = 0, 0.0
    for k in range(len(t)):
        while j < len(clicks) and clicks[j][0] <= k:
            est.on_goal_click(float(clicks[j][1]), float(clicks[j][2]))
            j += 1
        if k % every == 0 and k < len(s["est_x"]):
            est.update(Pose2D(float(s["est_x"][k]), float(s["est_y"][k]),
                              float(s["est_theta"][k])))
            m = est.m
        out[k] = m
    return out


def switcher_config_of(log: TrialLog, kind: str | None = None) -> SwitcherConfig:
    """The switcher configuration a trial ran with (``kind`` None = its own switcher; a trial
    without one gives the default EMICS configuration it carried)."""
    from ocu_server.trial.config import TrialConfig

    cfg = TrialConfig.model_validate(log.trial.config or {})
    k = kind or cfg.switcher
    if k in REGISTRY:
        conf: SwitcherConfig = getattr(cfg, REGISTRY[k].config_field)
        return conf
    return cfg.emics


def _kind_of(config: SwitcherConfig) -> str:
    for name, spec in REGISTRY.items():
        if type(config) is spec.config_type:
            return name
    raise ReplayError(f"no registered switcher takes a {type(config).__name__}")


@dataclass(frozen=True)
class _Compiled:
    engine: CompiledEngine
    i_err: int
    i_speed: int


_ENGINES: dict[Path, _Compiled] = {}


def _engine_for(config: EmicsConfig) -> _Compiled:
    """One lowered engine per rule base file (the fit replays thousands of times)."""
    path = Path(config.fll_path or SHIPPED_FLL)
    eng = _ENGINES.get(path)
    if eng is None:
        compiled = CompiledEngine.from_fll(path)
        names = list(compiled.spec.inputs)
        if sorted(names) != ["error", "speed"]:
            raise ValueError(f"fll_path: rule base inputs must be 'error' and 'speed', got "
                             f"{names}")
        eng = _ENGINES[path] = _Compiled(compiled, names.index("error"), names.index("speed"))
    return eng


def warm_up() -> float:
    """Compile (or load from numba's cache) the replay kernels; the seconds it took."""
    return fuzzy_lowered.warm_up(_engine_for(EmicsConfig()).engine)


def switch_times(inputs: ReplayInputs, config: SwitcherConfig) -> list[float]:
    """The times (s) a fresh switcher built from ``config`` switches at on ``inputs``: exactly
    what :func:`run_switcher` gives, without building a decision per tick (the filter,
    warm-up, gating and lockout of ``FilteredSwitcher.update`` and the fuzzy engine in one
    compiled loop, :func:`ocu_server.switching.fuzzy_kernels.switch_ticks`)."""
    t, ev, cv, ga = inputs.at_rate(config.rate_hz)
    if not (np.all(np.isfinite(ev)) and np.all(np.isfinite(cv))):
        raise ValueError("non-finite switcher input in the replay")
    e_arr = np.abs(ev - cv)
    if config.error_clamp is not None:
        e_arr = np.minimum(e_arr, config.error_clamp)
    gated = ~ga if config.gate_on_goal else np.zeros(len(t), dtype=np.bool_)
    threshold = isinstance(config, ThresholdConfig)
    thr = config.threshold if isinstance(config, ThresholdConfig) else 0.0
    eng = _engine_for(config if isinstance(config, EmicsConfig) else EmicsConfig())
    alpha = config.effective_alpha
    out = np.empty(len(t), dtype=np.int64)
    p = eng.engine.packed
    w = fuzzy_lowered.workspace(p)
    count, status = fuzzy_kernels.switch_ticks(
        np.ascontiguousarray(e_arr, dtype=np.float64), np.ascontiguousarray(cv, dtype=np.float64),
        np.ascontiguousarray(gated, dtype=np.bool_), alpha, 1.0 - alpha,
        config.effective_warmup_ticks, config.lockout_ticks, threshold, thr, p.ints, p.floats,
        w.ints, w.floats, eng.i_err, eng.i_speed, out)
    if status != fuzzy_kernels.STATUS_OK:
        raise_for(status)
    times: list[float] = t[out[:count]].tolist()
    return times


def run_switcher(inputs: ReplayInputs, config: SwitcherConfig, keep_decisions: bool = True
                 ) -> ReplayResult:
    """Feed ``inputs`` through a fresh switcher built from ``config`` (``keep_decisions``
    False: only the switch times, by :func:`switch_times` for EMICS and threshold)."""
    if type(config) not in (ThresholdConfig, EmicsConfig):
        return _run_plugin(inputs, config, keep_decisions)
    if not keep_decisions:
        return ReplayResult(switch_times(inputs, config))
    sw: Emics | ThresholdSwitcher = (ThresholdSwitcher(config)
                                     if isinstance(config, ThresholdConfig)
                                     else Emics(config if isinstance(config, EmicsConfig)
                                                else None))
    t, ev, cv, ga = inputs.at_rate(config.rate_hz)
    times: list[float] = []
    decisions: list[SwitchDecision] = []
    update = sw.update
    for i in range(len(t)):
        d = update(float(ev[i]), float(cv[i]), bool(ga[i]))
        if d.switch:
            times.append(float(t[i]))
        if keep_decisions:
            decisions.append(d)
    return ReplayResult(times, decisions)


def _run_plugin(inputs: ReplayInputs, config: SwitcherConfig, keep_decisions: bool
                ) -> ReplayResult:
    kind = _kind_of(config)
    spec = REGISTRY[kind]
    if spec.uses_intent and inputs.intent_max is None:
        raise ReplayError(f"switcher {kind!r} needs the intent input: "
                          "replay_inputs(log, intent=True)")
    sw = build_switcher(kind, config)
    every = round(inputs.sim_rate_hz / config.rate_hz)
    t, ev, cv, ga = inputs.at_rate(config.rate_hz)
    n = len(inputs.t)
    loa = inputs.loa if inputs.loa is not None else np.full(n, 1, dtype=np.int64)
    avail = inputs.availability_deg if inputs.availability_deg is not None else np.zeros(n)
    intent = inputs.intent_max if inputs.intent_max is not None else np.zeros(n)
    requests = list(inputs.operator_requests)
    times: list[float] = []
    decisions: list[SwitchDecision] = []
    j = 0
    for i in range(len(t)):
        k = i * every
        current = Loa.from_code(int(loa[k]))
        while j < len(requests) and requests[j][0] <= k:
            req = Loa(requests[j][1])
            if req is Loa.STOP:
                sw.on_operator_stop(float(inputs.t[requests[j][0]]))
            else:
                sw.operator_request(req, float(inputs.t[requests[j][0]]))
            j += 1
        d = sw.step(SwitcherInput(float(t[i]), float(ev[i]), float(cv[i]), bool(ga[i]), current,
                                  float(avail[k]), float(intent[k])))
        sw.take_events()
        if d.switch:
            times.append(float(t[i]))
        if keep_decisions:
            decisions.append(d)
    return ReplayResult(times, decisions)


def replay_trial(store: Store, trial_id: int, switcher_config: SwitcherConfig | None = None,
                 keep_decisions: bool = True) -> ReplayResult:
    """Replay trial ``trial_id``'s logged inputs through ``switcher_config`` (None = the
    trial's own switcher configuration)."""
    log = store.load_log(trial_id)
    config = switcher_config if switcher_config is not None else switcher_config_of(log)
    return run_switcher(replay_inputs(log, intent=needs_intent(config)), config, keep_decisions)


def needs_intent(config: SwitcherConfig) -> bool:
    """Whether the switcher of ``config`` reads the intent input (replay must re-run BOIR)."""
    return type(config) not in (EmicsConfig, ThresholdConfig) and \
        REGISTRY[_kind_of(config)].uses_intent


def logged_switch_times(log: TrialLog | Any, initiator: str = "emics") -> list[float]:
    """Times (s) of the logged ``loa_changed`` events by ``initiator``."""
    return [float(e["t"]) for e in log.events
            if e["type"] == "loa_changed" and e.get("initiator") == initiator]


@dataclass(frozen=True)
class PlaybackFrame:
    """One logged sample with what the OCU showed then: sim time ``t`` (s), true pose and
    estimate (x, y, theta: m, m, rad, world frame), the latest scan (None before the first
    recorded one) and the global plan ((N, 2) m; None = no plan)."""

    index: int
    t: float
    pose: tuple[float, float, float]
    estimate: tuple[float, float, float]
    scan: ScanRecord | None
    plan: F64 | None


class TrialPlayback:
    """A recorded trial, replayable sample by sample with its recorded scans and plans."""

    def __init__(self, store: Store, trial_id: int) -> None:
        self.log = store.load_log(trial_id)
        self.scans = store.load_scans(trial_id)
        self.plans = store.load_plans(trial_id)
        self._scan_t = [sc.t for sc in self.scans]
        self._plan_t = [p[1] for p in self.plans]

    def scan_at(self, t: float) -> ScanRecord | None:
        """The latest scan taken at or before ``t`` (s)."""
        i = bisect.bisect_right(self._scan_t, t + 1e-9)
        return self.scans[i - 1] if i else None

    def plan_at(self, t: float) -> F64 | None:
        """The global plan shown at ``t`` (s); None when there was none."""
        i = bisect.bisect_right(self._plan_t, t + 1e-9)
        if not i:
            return None
        pts = self.plans[i - 1][3]
        return pts if len(pts) else None

    def frames(self) -> Iterator[PlaybackFrame]:
        s = self.log.samples
        for i in range(len(s["t"])):
            t = float(s["t"][i])
            yield PlaybackFrame(
                i, t, (float(s["x"][i]), float(s["y"][i]), float(s["theta"][i])),
                (float(s["est_x"][i]), float(s["est_y"][i]), float(s["est_theta"][i])),
                self.scan_at(t), self.plan_at(t))
