"""Running a planned trial of a study: build the Trial, start it in the store, record it.

The one call the server (real time) and the batch runner (headless) share::

    run = prepare_trial(store, trial_id, simulated=False)   # Trial + TrialRecorder, running
    while not run.trial.ended:
        events = run.trial.step(inputs)
        run.recorder.record(run.trial.snapshot(), events)
    run.recorder.finish("completed")            # or "aborted" (experimenter), then TLX

A baseline trial (the secondary task alone) has no route to drive: its task is triggered at
t = 0 and the trial is over when the task is closed (:attr:`PreparedTrial.done`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ocu_server.arena import Arena, ArenaError, load_arena
from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.recorder import TrialRecorder
from ocu_server.experiment.store import Store, TrialRecord
from ocu_server.experiment.study import StudyDefinition
from ocu_server.operators.base import Operator
from ocu_server.operators.negotiation import with_negotiation
from ocu_server.switching import ControlMode
from ocu_server.tasks.floor_plan import placements_of, randomise_placements
from ocu_server.tasks.prompts import attach_task_content
from ocu_server.trial.config import TrialConfig
from ocu_server.trial.trial import Trial
from ocu_server.trial.types import Event

__all__ = ["PreparedTrial", "TrialPlan", "begin_recording", "build_planned_trial", "build_trial",
           "drain_pending",
           "plan_trial", "prepare_trial", "run_headless", "start_built_trial", "trial_config_for",
           "trial_done", "trial_end_reason", "trial_seed"]


def trial_seed(study: StudyDefinition, participant_index: int, order_index: int,
               attempt: int) -> int:
    """Deterministic per-trial seed from the study seed and the trial's place in the plan."""
    ss = np.random.SeedSequence([study.seed, participant_index, order_index, attempt])
    return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def trial_config_for(study: StudyDefinition, tr: TrialRecord) -> TrialConfig:
    if tr.kind == "training":
        return study.training_config()
    if tr.kind == "baseline":
        return TrialConfig(mode=ControlMode.TELEOP, switcher="none",
                           max_time_s=study.trial_time_limit_s, localisation="truth")
    return study.trial_config(study.condition(tr.condition))


@dataclass
class PreparedTrial:
    """A running trial of a study with its recorder."""

    record: TrialRecord
    study: StudyDefinition
    trial: Trial
    recorder: TrialRecorder

    @property
    def is_baseline(self) -> bool:
        return self.record.kind == "baseline"

    @property
    def end_reason(self) -> str:
        return trial_end_reason(self.trial, self.is_baseline)

    @property
    def done(self) -> bool:
        """Route completed / time limit (a baseline: its task closed)."""
        return trial_done(self.trial, self.is_baseline)


def trial_end_reason(trial: Trial, is_baseline: bool) -> str:
    """The ``end_reason`` a finished study trial is stored with."""
    if is_baseline:
        return "baseline task done"
    return "route completed" if trial.completed else "time limit"


def trial_done(trial: Trial, is_baseline: bool) -> bool:
    """Route completed / time limit (a baseline: its task closed)."""
    if is_baseline:
        return (trial.tasks.current is None and bool(trial.tasks.history)) or trial.ended
    return trial.ended


def build_trial(arena: Arena, config: TrialConfig, seed: int, *,
                randomise: bool = True) -> Trial:
    """The Trial of a study trial: victims/hazards placed at random from ``seed`` (unless
    ``randomise`` is False), task content attached. Shared by :func:`prepare_trial` (server,
    headless runs) and the batch workers, so both build bit-identical trials."""
    if randomise:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x91AC,)))
        arena = randomise_placements(arena, rng)
    trial = Trial(arena, config, seed=seed)
    attach_task_content(trial)
    return trial


@dataclass(frozen=True)
class TrialPlan:
    """What :func:`plan_trial` read from the store to build one trial (no store needed after)."""

    record: TrialRecord
    study: StudyDefinition
    seed: int
    config: TrialConfig


def plan_trial(store: Store, trial_id: int, *, seed: int | None = None,
               config_override: dict[str, Any] | None = None) -> TrialPlan:
    """Read (never write) what starting planned trial ``trial_id`` needs; StudyError when it
    is not planned."""
    tr = store.get_trial(trial_id)
    study = store.get_study_by_id(tr.study_id).definition
    p = next(x for x in store.list_participants(study.name) if x.id == tr.participant_id)
    if tr.status != "planned":
        raise StudyError("bad_status", f"trial {trial_id} is {tr.status}, not planned")
    s = trial_seed(study, p.index, tr.order_index, tr.attempt) if seed is None else int(seed)
    config = trial_config_for(study, tr)
    if config_override:
        config = config.model_copy(update=config_override)
    return TrialPlan(tr, study, s, config)


def build_planned_trial(plan: TrialPlan, *, randomise: bool = True) -> Trial:
    """Load the plan's arena and build its Trial (:func:`build_trial`). Touches no store: the
    server runs it in a worker thread."""
    try:
        arena: Arena = load_arena(plan.record.arena)
    except ArenaError as exc:
        raise StudyError("bad_study", f"trial {plan.record.id}: {exc}") from exc
    return build_trial(arena, plan.config, plan.seed, randomise=randomise)


def begin_recording(plan: TrialPlan, trial: Trial, recorder: TrialRecorder) -> None:
    """What a trial's recording starts with, wherever it runs (here or in a server worker): a
    baseline trial opens its task now, and the Trial's events so far go to the recorder."""
    if plan.record.kind == "baseline":
        baseline = plan.study.baseline
        trial.trigger_task(baseline.task if baseline is not None else "mental_rotation")
    recorder.add_events(drain_pending(trial))


def start_built_trial(store: Store, plan: TrialPlan, trial: Trial, *, simulated: bool,
                      force: bool = False,
                      recorder_kwargs: dict[str, Any] | None = None) -> PreparedTrial:
    """Mark the built trial running in the store and attach its recorder (StudyError, nothing
    written, when it may not start now)."""
    record = store.start_trial(plan.record.id, seed=plan.seed,
                               config=plan.config.model_dump(mode="json"), simulated=simulated,
                               placements=placements_of(trial.arena), force=force)
    recorder = TrialRecorder(store, plan.record.id,
                             **{"recording": plan.study.recording, **(recorder_kwargs or {})})
    begin_recording(plan, trial, recorder)
    return PreparedTrial(record, plan.study, trial, recorder)


def prepare_trial(store: Store, trial_id: int, *, simulated: bool, seed: int | None = None,
                  force: bool = False, randomise: bool = True,
                  config_override: dict[str, Any] | None = None,
                  recorder_kwargs: dict[str, Any] | None = None) -> PreparedTrial:
    """Start planned trial ``trial_id``: load its arena (victims/hazards placed at random from
    the seed), build its TrialConfig and Trial (task content seeded by the trial), mark it
    running in the store and return it with a TrialRecorder. Raises StudyError (nothing
    written) when the trial may not start now. (:func:`plan_trial`, :func:`build_trial` and
    :func:`start_built_trial` in one call.)"""
    plan = plan_trial(store, trial_id, seed=seed, config_override=config_override)
    trial = build_planned_trial(plan, randomise=randomise)
    return start_built_trial(store, plan, trial, simulated=simulated, force=force,
                             recorder_kwargs=recorder_kwargs)


def drain_pending(trial: Trial) -> list[Event]:
    """Events emitted outside ``step`` (at construction, t = 0, and by experimenter triggers
    such as ``trigger_task``), taken now for the recorder rather than with the next step."""
    return trial.flush_events()


def run_headless(store: Store, trial_id: int,
                 operator_factory: Callable[[Arena, TrialRecord], Operator],
                 *, simulated: bool = True, force: bool = False,
                 config_override: dict[str, Any] | None = None) -> TrialRecord:
    """Run one planned trial to its end with a simulated operator built by
    ``operator_factory(arena, trial_record)`` (the arena with this trial's placements),
    recording it; returns the finished trial record."""
    run = prepare_trial(store, trial_id, simulated=simulated, force=force,
                        config_override=config_override)
    operator = with_negotiation(operator_factory(run.trial.arena, run.record),
                                run.trial.config.switcher, int(run.record.seed or 0))
    events: list[Event] = list(run.trial.events)
    while not run.done:
        inp = operator.act(run.trial.snapshot(), events)
        events = run.trial.step(inp)
        run.recorder.record(run.trial.snapshot(), events)
    return run.recorder.finish("completed", run.end_reason)
