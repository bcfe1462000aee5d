"""The experimenter-console API: pydantic inputs/outputs over the Store and a live trial, so the
server's REST/WebSocket handlers are one-liners. Every refusal is a :class:`StudyError`
(``code`` + one-line ``message``; :class:`ErrorOut` is its wire form) and writes nothing.

Live operations take the :class:`~ocu_server.experiment.session.PreparedTrial` the server
keeps for the running session (the server owns the real-time loop and the tick lock).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.metrics import MetricsConfig, trial_metrics
from ocu_server.experiment.session import PreparedTrial, drain_pending, prepare_trial
from ocu_server.experiment.store import Store, TrialRecord
from ocu_server.experiment.study import PARTICIPANT_CODE_RE
from ocu_server.tasks.tlx import TlxAnswer, tlx_form

__all__ = [
    "AbortTrial",
    "ErrorOut",
    "ExperimentService",
    "MarkEvent",
    "ParticipantOut",
    "RegisterParticipant",
    "StartTrial",
    "StudyStatusOut",
    "TlxOut",
    "TrialOut",
    "Trigger",
]


class _In(BaseModel):
    # strict: no bool or string stands for a number (REST bodies)
    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


class RegisterParticipant(_In):
    code: str = Field(pattern=PARTICIPANT_CODE_RE.pattern,
                      description="pseudonymous code, never a name")


class StartTrial(_In):
    """Start the participant's next trial (``trial_id`` None) or a given one."""

    participant: str = Field(pattern=PARTICIPANT_CODE_RE.pattern)
    trial_id: int | None = None
    force: bool = Field(default=False, description="override the assigned order")
    simulated: bool = False


class AbortTrial(_In):
    reason: str = Field(default="aborted by the experimenter", max_length=500)


class MarkEvent(_In):
    """A hand mark like the original experimenter pad."""

    label: Literal["trial_start", "trial_end", "task_start", "task_end", "note"]
    note: str | None = Field(default=None, max_length=500)


class Trigger(_In):
    """Trigger laser noise for ``duration_s`` (s) or a secondary task by hand."""

    kind: Literal["noise", "task"]
    duration_s: float = Field(default=10.0, gt=0.0, le=3600.0)
    sigma_factor: float = Field(default=0.2, gt=0.0, le=5.0)
    task: Literal["mental_rotation", "floor_plan"] = "mental_rotation"


class ErrorOut(BaseModel):
    code: str
    message: str

    @classmethod
    def of(cls, exc: StudyError) -> ErrorOut:
        return cls(code=exc.code, message=exc.message)


class TrialOut(BaseModel):
    id: int
    participant: str
    kind: str
    condition: str
    order_index: int
    attempt: int
    status: str
    passed: bool | None
    seed: int | None
    sim_time_s: float | None
    end_reason: str | None

    @classmethod
    def of(cls, tr: TrialRecord) -> TrialOut:
        return cls(id=tr.id, participant=tr.participant, kind=tr.kind, condition=tr.condition,
                   order_index=tr.order_index, attempt=tr.attempt, status=tr.status,
                   passed=tr.passed, seed=tr.seed, sim_time_s=tr.sim_time_s,
                   end_reason=tr.end_reason)


class ParticipantOut(BaseModel):
    code: str
    index: int
    trials: list[TrialOut]
    next_trial: TrialOut | None


class StudyStatusOut(BaseModel):
    name: str
    design: str
    conditions: list[str]
    participants: list[ParticipantOut]


class TlxOut(BaseModel):
    trial_id: int
    raw: float
    weighted: float | None


class ExperimentService:
    """Stateless over one Store (one per thread)."""

    def __init__(self, store: Store) -> None:
        self.store = store

    # -- study / participants -------------------------------------------------------------
    def participant(self, study: str, code: str) -> ParticipantOut:
        p = self.store.get_participant(study, code)
        nxt = self.store.next_trial(study, code)
        return ParticipantOut(code=p.code, index=p.index,
                              trials=[TrialOut.of(t) for t in self.store.list_trials(study,
                                                                                     code)],
                              next_trial=None if nxt is None else TrialOut.of(nxt))

    def status(self, study: str) -> StudyStatusOut:
        st = self.store.get_study(study)
        return StudyStatusOut(
            name=st.name, design=st.definition.design,
            conditions=[c.name for c in st.definition.conditions],
            participants=[self.participant(study, p.code)
                          for p in self.store.list_participants(study)])

    def register(self, study: str, req: RegisterParticipant) -> ParticipantOut:
        self.store.register_participant(study, req.code)
        return self.participant(study, req.code)

    def retry(self, trial_id: int) -> TrialOut:
        return TrialOut.of(self.store.retry_trial(trial_id))

    # -- live trial -----------------------------------------------------------------------
    def start(self, study: str, req: StartTrial, **prepare_kwargs: Any) -> PreparedTrial:
        """Prepare + start (the server then steps ``run.trial`` and feeds ``run.recorder``)."""
        return prepare_trial(self.store, self.trial_to_start(study, req),
                             simulated=req.simulated, force=req.force, **prepare_kwargs)

    def trial_to_start(self, study: str, req: StartTrial) -> int:
        """The id of the trial ``req`` starts (the participant's next one by default)."""
        if req.trial_id is None:
            nxt = self.store.next_trial(study, req.participant)
            if nxt is None:
                self.store.get_participant(study, req.participant)  # unknown -> error
                raise StudyError("no_trials", f"{req.participant!r} has no planned trial left "
                                 "(done, or an aborted/incomplete trial needs a retry)")
            trial_id = nxt.id
        else:
            tr = self.store.get_trial(trial_id := req.trial_id)
            if tr.participant != req.participant:
                raise StudyError("unknown_trial", f"trial {trial_id} is not "
                                 f"{req.participant!r}'s")
        return trial_id

    def complete(self, run: PreparedTrial) -> TrialOut:
        return TrialOut.of(run.recorder.finish("completed", run.end_reason))

    def abort(self, run: PreparedTrial, req: AbortTrial) -> TrialOut:
        run.recorder.mark(run.trial.t, "trial_end", note=req.reason)
        return TrialOut.of(run.recorder.finish("aborted", req.reason))

    def mark(self, run: PreparedTrial, req: MarkEvent) -> None:
        run.recorder.mark(run.trial.t, req.label, note=req.note)

    def trigger(self, run: PreparedTrial, req: Trigger) -> dict[str, Any] | None:
        """Trigger noise or a task between two ticks; returns the task prompt (or None)."""
        if req.kind == "noise":
            run.trial.trigger_noise(req.duration_s, req.sigma_factor)
            run.recorder.mark(run.trial.t, "noise_triggered", duration_s=req.duration_s,
                              sigma_factor=req.sigma_factor)
            return None
        if run.trial.tasks.current is not None:
            raise StudyError("bad_status", f"task {run.trial.tasks.current.id} is still open")
        run.trial.trigger_task(req.task)
        events = drain_pending(run.trial)
        run.recorder.add_events(events)
        prompts = [e.data for e in events if e.type == "task_prompt"]
        return prompts[0] if prompts else None

    # -- questionnaires / results ---------------------------------------------------------
    def tlx_form(self) -> dict[str, Any]:
        return tlx_form()

    def submit_tlx(self, trial_id: int, answer: TlxAnswer | dict[str, Any]) -> TlxOut:
        data = answer.model_dump() if isinstance(answer, TlxAnswer) else answer
        score = self.store.save_tlx(trial_id, data)
        return TlxOut(trial_id=trial_id, raw=score.raw, weighted=score.weighted)

    def metrics(self, trial_id: int, config: MetricsConfig | None = None) -> dict[str, Any]:
        return trial_metrics(self.store.load_log(trial_id), config)
