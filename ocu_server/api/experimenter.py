"""The experimenter console's REST API under ``/api/experiment`` (token-protected).

Every endpoint needs ``Authorization: Bearer <token>`` (``ServerSettings.experimenter_token``;
401 otherwise). The one exception to "the experimenter's token" is the participant's NASA-TLX:
``POST /api/experiment/trials/{id}/tlx`` also accepts the one-time token that came with that
trial's ``task_prompt`` of kind ``tlx`` (valid for that trial's TLX only).

A started trial runs as a live session (``SessionManager.adopt``) whose tick listener feeds the
trial's :class:`~ocu_server.experiment.recorder.TrialRecorder`; when the Trial ends the trial is
completed in the store and the session's clients get the TLX prompt (docs/protocol.md).
With worker processes (``--workers``) the trial runs in a worker like any session
(``SessionManager.adopt_plan``, ``api.worker_study``): it is built, ticked and recorded there,
and this process (the only writer of the study database) writes the rows the worker sends
(:class:`RemoteStudy`); marks, triggers and aborts are calls to the worker. A study session
that fails, or whose worker dies, leaves its trial ``incomplete`` with the reason (its rows so
far kept).
Requests and tick listeners run on the server's event loop, between ticks, on one SQLite
connection. The slow parts never block the loop: a trial's start builds its arena and Trial in
a worker thread (the store is read before and written after, on the loop), and the metrics
(read-only) run in a worker thread on their own connection to the same database file.

Errors: a :class:`StudyError` is answered as JSON ``{"code", "message"}`` with 404 (unknown
study/participant/trial), 422 (malformed input: bad code, bad TLX, bad study) or 409 (refused
now: out of order, a trial already running, wrong status); nothing was written.
"""

from __future__ import annotations

import asyncio
import logging
import secrets
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Depends, FastAPI, Header, HTTPException, Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field

from ocu_server.api.manager import AnySession, SessionLimitError, SessionManager
from ocu_server.api.session import send_prompt
from ocu_server.api.settings import ServerSettings
from ocu_server.api.workers import RemoteSession
from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.service import (
    AbortTrial,
    ExperimentService,
    MarkEvent,
    ParticipantOut,
    RegisterParticipant,
    StartTrial,
    StudyStatusOut,
    TlxOut,
    TrialOut,
    Trigger,
)
from ocu_server.experiment.session import (
    PreparedTrial,
    TrialPlan,
    build_planned_trial,
    plan_trial,
    start_built_trial,
)
from ocu_server.experiment.store import Store, TrialRecord
from ocu_server.experiment.study import parse_study
from ocu_server.trial.types import Event, TrialState

__all__ = ["ExperimentState", "LiveTrial", "install_experimenter", "router",
           "status_for_error", "tlx_prompt"]

log = logging.getLogger("ocu_server.api")

NOT_FOUND = frozenset(("unknown_study", "unknown_participant", "unknown_trial",
                       "unknown_condition"))
MALFORMED = frozenset(("bad_participant_code", "bad_tlx", "bad_answer", "bad_study",
                       "export_format"))


def status_for_error(exc: StudyError) -> int:
    """HTTP status of a refused experiment operation."""
    if exc.code in NOT_FOUND:
        return 404
    if exc.code in MALFORMED:
        return 422
    return 409


@dataclass
class LiveTrial:
    """A study trial running as a live session: in this process (``run``: its Trial and
    recorder here) or in a worker process (``run`` None, ``session`` a RemoteSession)."""

    record: TrialRecord
    session: AnySession
    study: str
    run: PreparedTrial | None = None
    tlx_token: str = field(default_factory=lambda: secrets.token_urlsafe(16))
    finished: bool = False
    initial_prompts: list[dict[str, Any]] = field(default_factory=list)
    prompts_sent: bool = False
    tlx: dict[str, Any] | None = None  # the TLX prompt, until the TLX is stored
    tlx_sent_to: set[str] = field(default_factory=set)  # client ids

    @property
    def trial_id(self) -> int:
        return self.record.id


class ExperimentState:
    """The experiment side of one server: the Store (opened lazily on the event loop), the
    service over it, the token and the live study trials (by trial id)."""

    def __init__(self, settings: ServerSettings) -> None:
        self.settings = settings
        self.token: str = settings.experimenter_token or secrets.token_urlsafe(16)
        self._store: Store | None = None
        self.live: dict[int, LiveTrial] = {}

    @property
    def store(self) -> Store:
        if self._store is None:
            # One connection used only from the event loop (requests and tick listeners).
            self._store = Store(self.settings.db, check_same_thread=False)
        return self._store

    @property
    def service(self) -> ExperimentService:
        return ExperimentService(self.store)

    def close(self) -> None:
        if self._store is not None:
            self._store.close()
            self._store = None

    def live_for(self, trial_id: int) -> LiveTrial:
        lt = self.live.get(trial_id)
        if lt is None or lt.finished:
            tr = self.store.get_trial(trial_id)  # unknown -> 404
            raise StudyError("bad_status", f"trial {trial_id} is {tr.status}, not running live")
        return lt

    def session_of(self, trial_id: int) -> str | None:
        lt = self.live.get(trial_id)
        return None if lt is None else lt.session.id


def tlx_prompt(trial_id: int, token: str, form: dict[str, Any]) -> dict[str, Any]:
    """The ``task_prompt`` (kind ``tlx``) the participant's OCU gets when a study trial ends."""
    return {"id": f"tlx-{trial_id}", "kind": "tlx", "trial_id": trial_id,
            "question": "How was the workload of this trial? (NASA-TLX)", "form": form,
            "submit": f"/api/experiment/trials/{trial_id}/tlx", "token": token}


# -------------------------------------------------------------------------- auth
def _state(request: Request) -> ExperimentState:
    st: ExperimentState = request.app.state.experiment
    return st


def _bearer(authorization: str | None) -> str | None:
    if not authorization:
        return None
    scheme, _, value = authorization.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def _unauthorized() -> HTTPException:
    return HTTPException(401, "missing or wrong experimenter token "
                              "(Authorization: Bearer <token>)",
                         headers={"WWW-Authenticate": "Bearer"})


def require_token(request: Request,
                  authorization: Annotated[str | None, Header()] = None) -> None:
    """The experimenter's token, compared in constant time."""
    got = _bearer(authorization)
    if got is None or not secrets.compare_digest(got.encode(), _state(request).token.encode()):
        raise _unauthorized()


Auth = Depends(require_token)
router = APIRouter(prefix="/api/experiment", tags=["experiment"])


# -------------------------------------------------------------------------- bodies
class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)  # no bool/str for a number


class LoaBody(_Body):
    model_config = ConfigDict(extra="forbid", strict=True)
    loa: Literal["stop", "teleoperation", "autonomy"]


class StartBody(_Body):
    trial_id: int | None = Field(None, ge=1)
    force: bool = False


class StartedOut(BaseModel):
    trial: TrialOut
    session: str
    ws: str
    watch: str


class StudySummary(BaseModel):
    name: str
    description: str
    design: str
    conditions: list[str]
    participants: int


class LiveStatusOut(StudyStatusOut):
    live: dict[int, str]  # running trial id -> session id


# -------------------------------------------------------------------------- studies
@router.get("/studies", dependencies=[Auth])
async def list_studies(request: Request) -> list[StudySummary]:
    st = _state(request)
    return [StudySummary(name=s.name, description=s.definition.description,
                         design=s.definition.design,
                         conditions=[c.name for c in s.definition.conditions],
                         participants=len(st.store.list_participants(s.name)))
            for s in st.store.list_studies()]


def _arena_refs(body: dict[str, Any]) -> list[Any]:
    """Every arena a study definition names (study, conditions, training)."""
    refs: list[Any] = [body.get("arena")]
    conditions = body.get("conditions")
    if isinstance(conditions, list):
        refs.extend(c.get("arena") for c in conditions if isinstance(c, dict))
    training = body.get("training")
    if isinstance(training, dict):
        refs.append(training.get("arena"))
    return [r for r in refs if r is not None]


def arena_allowed(ref: str) -> bool:
    """An arena a remote experimenter may name: a listed arena name, or a path that resolves
    inside one of the arena folders (``$OCU_SIM_ARENAS``, the shipped ``arenas/``). Never an
    arbitrary file of the server."""
    from pathlib import Path

    from ocu_server.arena import list_arenas
    from ocu_server.arena.loader import arena_search_dirs

    if ref in {a.name for a in list_arenas()}:
        return True
    try:
        target = Path(ref).expanduser().resolve()
    except (OSError, RuntimeError, ValueError):
        return False
    for root in arena_search_dirs():
        try:
            if target.is_relative_to(root.resolve()) and target != root.resolve():
                return True
        except OSError:
            continue
    return False


@router.post("/studies", status_code=201, dependencies=[Auth])
async def create_study(request: Request, body: dict[str, Any]) -> LiveStatusOut:
    """Create a study from its definition (the YAML of ``ocu-sim study create`` as JSON).

    Arenas must be arena names (``GET /api/arenas``) or paths inside the arena folders (422)."""
    for ref in _arena_refs(body):
        if not isinstance(ref, str) or not arena_allowed(ref):
            raise StudyError("bad_study", f"arena {str(ref)[:200]!r}: not a known arena name "
                                          "or a path under the arena folders")
    st = _state(request)
    st.store.create_study(parse_study(body, source="request"))
    return _status(st, str(body["name"]))


def _status(st: ExperimentState, study: str) -> LiveStatusOut:
    base = st.service.status(study)
    live = {tid: lt.session.id for tid, lt in st.live.items()
            if not lt.finished and lt.study == study}
    return LiveStatusOut(**base.model_dump(), live=live)


@router.get("/studies/{study}", dependencies=[Auth])
async def study_status(request: Request, study: str) -> LiveStatusOut:
    """Participants with their assigned order, trial statuses and the live sessions."""
    return _status(_state(request), study)


@router.post("/studies/{study}/participants", status_code=201, dependencies=[Auth])
async def register(request: Request, study: str, body: dict[str, Any]) -> ParticipantOut:
    """Register a pseudonymous participant (``{"code": "P07"}``); plans their trials."""
    code = body.get("code")
    extra = set(body) - {"code"}
    if not isinstance(code, str) or extra:
        raise StudyError("bad_participant_code", "the body must be {\"code\": \"<code>\"}")
    from ocu_server.experiment.study import check_participant_code

    check_participant_code(code)
    return _state(request).service.register(study, RegisterParticipant(code=code))


@router.get("/studies/{study}/participants/{code}", dependencies=[Auth])
async def participant(request: Request, study: str, code: str) -> ParticipantOut:
    return _state(request).service.participant(study, code)


@router.post("/studies/{study}/participants/{code}/start", status_code=201,
             dependencies=[Auth])
async def start_trial(request: Request, study: str, code: str,
                      body: StartBody | None = None) -> StartedOut:
    """Start the participant's next trial in the assigned order (or ``trial_id``, which must
    be next unless ``force``) as a live session; 409 when out of order or one is running."""
    st = _state(request)
    manager: SessionManager = request.app.state.manager
    settings: ServerSettings = request.app.state.settings
    b = body or StartBody()
    if len(manager.sessions) >= settings.max_sessions:
        raise HTTPException(429, f"at most {settings.max_sessions} sessions")
    # A finished trial's session (kept for its TLX prompt) makes way for the next one.
    for tid, lt in list(st.live.items()):
        if lt.finished and lt.study == study and lt.record.participant == code:
            del st.live[tid]
            await manager.delete(lt.session.id)
    req = StartTrial(participant=code, trial_id=b.trial_id, force=b.force)
    override = {"sim_rate_hz": settings.sim_rate_hz}
    plan = plan_trial(st.store, st.service.trial_to_start(study, req), config_override=override)
    if manager.pool is not None:
        lt = await _start_in_worker(st, manager, plan, study, req)
    else:
        lt = await _start_in_process(st, manager, plan, study, req)
    tid = lt.trial_id
    return StartedOut(trial=TrialOut.of(st.store.get_trial(tid)), session=lt.session.id,
                      ws=f"/ws/sessions/{lt.session.id}",
                      watch=f"/?session={lt.session.id}&role=observer")


def _labels(config: Any) -> tuple[str, str]:
    """A study trial's (mode, switcher) as its session shows them."""
    return str(getattr(config.mode, "value", config.mode)), str(config.switcher)


async def _start_in_process(st: ExperimentState, manager: SessionManager, plan: TrialPlan,
                            study: str, req: StartTrial) -> LiveTrial:
    # Store reads and writes on the loop (one connection); the slow part (arena load, Trial
    # construction: 0.2-0.5 s) in a worker thread, so no other session's stream stalls.
    built = await asyncio.to_thread(build_planned_trial, plan)
    run = start_built_trial(st.store, plan, built, simulated=req.simulated, force=req.force)
    tid = run.record.id
    mode, switcher = _labels(run.trial.config)
    try:
        session = await manager.adopt(run.trial, run.trial.arena, arena_name=run.record.arena,
                                      mode=mode, switcher=switcher,
                                      seed=int(run.record.seed or 0), session_id=f"trial-{tid}")
    except (SessionLimitError, ValueError) as exc:
        st.service.abort(run, AbortTrial(reason=f"could not start the session: {exc}"))
        raise HTTPException(429 if isinstance(exc, SessionLimitError) else 409,
                            str(exc)) from None
    lt = LiveTrial(record=run.record, session=session, study=study, run=run)
    lt.initial_prompts = [e.data for e in run.trial.events if e.type == "task_prompt"] \
        if run.is_baseline else []
    st.live[tid] = lt
    session.tick_listeners.append(lambda s, ev: _on_tick(st, lt, s, ev))
    session.close_listeners.append(lambda _s: _on_close(st, lt))
    session.fail_listeners.append(lambda s: _on_failed(st, lt, s.failed or "failed"))
    run.recorder.mark(run.trial.t, "trial_start", note="started from the console")
    return lt


async def _start_in_worker(st: ExperimentState, manager: SessionManager, plan: TrialPlan,
                           study: str, req: StartTrial) -> LiveTrial:
    """Build, tick and record the trial in a worker; this process marks it running (with the
    placements the worker drew) and writes its rows."""
    tid = plan.record.id
    mode, switcher = _labels(plan.config)
    started: list[TrialRecord] = []

    def begin(placements: Any) -> None:  # as start_built_trial, on the loop
        started.append(st.store.start_trial(
            tid, seed=plan.seed, config=plan.config.model_dump(mode="json"),
            simulated=req.simulated, placements=placements, force=req.force))

    link = RemoteStudy(st, tid)
    try:
        session = await manager.adopt_plan(plan, begin, link, mode=mode, switcher=switcher,
                                           session_id=f"trial-{tid}")
    except (SessionLimitError, ValueError, LookupError) as exc:
        if started and st.store.get_trial(tid).status == "running":  # end it as in-process
            st.store.finish_trial(tid, "aborted", reason=f"could not start the session: {exc}")
        raise HTTPException(429 if isinstance(exc, SessionLimitError) else 409,
                            str(exc)) from None
    lt = LiveTrial(record=started[0], session=session, study=study)
    st.live[tid] = lt
    session.close_listeners.append(lambda _s: _on_close(st, lt))
    link.attach(lt)
    return lt


class RemoteStudy:
    """The front's end of a study trial in a worker (``workers.StudyLink``): writes the rows
    the worker's recorder flushes and ends the trial in the store when the worker says. Rows
    and the end may arrive before :meth:`attach` (the start's answer and the first rows can
    come in one read): they are written at once, the live trial learns of the end when
    attached."""

    def __init__(self, st: ExperimentState, trial_id: int) -> None:
        self.st = st
        self.trial_id = trial_id
        self.lt: LiveTrial | None = None
        self.rows_written = 0
        self._ended: str | None = None  # "completed" / "aborted" / "failed" before attach

    def attach(self, lt: LiveTrial) -> None:
        self.lt = lt
        if self._ended is not None:
            lt.finished = True
            if self._ended == "completed":
                self._send_tlx(lt)

    def on_rows(self, rows: Any) -> None:
        try:
            self.st.store.append_log(self.trial_id, rows.samples, rows.events, rows.task_items,
                                     rows.task_answers, scans=rows.scans, plans=rows.plans)
            self.rows_written += 1
        except Exception as exc:  # a study must not go on silently without its record
            log.exception("trial %s: its rows could not be written", self.trial_id)
            reason = f"recording failed: {type(exc).__name__}: {exc}"
            if self.lt is not None:
                assert isinstance(self.lt.session, RemoteSession)
                self.lt.session.fail(reason)
            self.on_failed(reason)

    def on_end(self, status: str, reason: str, sim_time_s: float) -> None:
        self.st.store.finish_trial(self.trial_id, "completed" if status == "completed"
                                   else "aborted", reason=reason, sim_time_s=sim_time_s)
        self._ended = status
        if self.lt is not None:
            self.lt.finished = True
            if status == "completed":
                self._send_tlx(self.lt)

    def _send_tlx(self, lt: LiveTrial) -> None:
        lt.tlx = tlx_prompt(lt.trial_id, lt.tlx_token, self.st.service.tlx_form())
        assert isinstance(lt.session, RemoteSession)
        lt.session.tell("study_tlx", lt.session.id, lt.tlx)

    def on_failed(self, reason: str) -> None:
        if self._ended is not None:
            return
        self._ended = "failed"
        if self.lt is not None:
            _on_failed(self.st, self.lt, reason)
        else:
            _mark_incomplete(self.st, self.trial_id, reason)


def _on_tick(st: ExperimentState, lt: LiveTrial, state: TrialState,
             events: list[Event]) -> None:
    """Record one tick; complete the trial in the store when the Trial ends (in-process)."""
    assert lt.run is not None
    if lt.finished:
        if lt.tlx is not None and not set(lt.session.clients) <= lt.tlx_sent_to:
            _send_tlx(lt)  # a client that (re)joined after the end gets the TLX too
        return
    if lt.initial_prompts and not lt.prompts_sent and lt.session.driver is not None:
        lt.prompts_sent = True  # a baseline's task was opened before anyone was connected
        for p in lt.initial_prompts:
            send_prompt(lt.session, p)
    lt.run.recorder.record(state, events)
    if lt.run.done:
        lt.finished = True
        lt.run.recorder.mark(state.t, "trial_end", note=lt.run.end_reason)
        st.service.complete(lt.run)
        lt.tlx = tlx_prompt(lt.trial_id, lt.tlx_token, st.service.tlx_form())
        _send_tlx(lt)


def _send_tlx(lt: LiveTrial) -> None:
    """The TLX prompt to every client of the session that has not had it yet."""
    if lt.tlx is not None:
        lt.tlx_sent_to |= send_prompt(lt.session, lt.tlx, lt.tlx_sent_to)


def _on_close(st: ExperimentState, lt: LiveTrial) -> None:
    """The session stopped (deleted, server shutdown) while the trial ran: abort it (in a
    worker: the worker ends its recording and the trial, see ``RemoteStudy.on_end``)."""
    if not lt.finished:
        lt.finished = True
        if lt.run is None:
            return
        try:
            st.service.abort(lt.run, AbortTrial(reason="the live session was closed"))
        except StudyError as exc:
            log.warning("trial %s: %s", lt.trial_id, exc)


def _on_failed(st: ExperimentState, lt: LiveTrial, reason: str) -> None:
    """The trial's session failed (its ticks, its recorder, its worker process died): the
    trial is ``incomplete`` with the reason; what was recorded stays."""
    if lt.finished:
        return
    lt.finished = True
    if lt.run is not None:  # in-process: commit what the recorder holds first
        try:
            lt.run.recorder.close_rows()
        except Exception:
            log.exception("trial %s: its last rows could not be written", lt.trial_id)
    _mark_incomplete(st, lt.trial_id, reason)


def _mark_incomplete(st: ExperimentState, trial_id: int, reason: str) -> None:
    try:
        st.store.recover_trial(trial_id, reason=f"interrupted: session failed: {reason}")
    except Exception:
        log.exception("trial %s: could not be marked incomplete", trial_id)


# -------------------------------------------------------------------------- live trials
async def _call(lt: LiveTrial, kind: str, *args: Any) -> Any:
    """A study call to the worker of a live trial (``workers.RemoteSession.study_rpc``); a
    session that is gone or whose worker died: 409, as a trial that is not live."""
    s = lt.session
    assert isinstance(s, RemoteSession)
    try:
        return await s.study_rpc(kind, *args)
    except LookupError as exc:
        raise StudyError("bad_status", f"trial {lt.trial_id}'s session is gone: "
                         f"{s.failed or exc}") from None


@router.get("/trials/{trial_id}", dependencies=[Auth])
async def trial(request: Request, trial_id: int) -> dict[str, Any]:
    st = _state(request)
    out = TrialOut.of(st.store.get_trial(trial_id)).model_dump()
    lt = st.live.get(trial_id)
    out["session"] = None if lt is None else lt.session.id
    out["live"] = lt is not None and not lt.finished
    return out


@router.post("/trials/{trial_id}/abort", dependencies=[Auth])
async def abort(request: Request, trial_id: int, body: AbortTrial | None = None) -> TrialOut:
    """Abort a running trial (it can be retried); its session is closed."""
    st = _state(request)
    manager: SessionManager = request.app.state.manager
    lt = st.live_for(trial_id)
    req = body or AbortTrial()
    if lt.run is not None:
        out = st.service.abort(lt.run, req)
    else:
        await _call(lt, "study_abort", req.reason)  # its end is written by now
        out = TrialOut.of(st.store.get_trial(trial_id))
    lt.finished = True
    st.live.pop(trial_id, None)
    await manager.delete(lt.session.id)
    return out


@router.post("/trials/{trial_id}/retry", status_code=201, dependencies=[Auth])
async def retry(request: Request, trial_id: int) -> TrialOut:
    """Plan a new attempt of an aborted or incomplete trial."""
    return _state(request).service.retry(trial_id)


@router.post("/trials/{trial_id}/mark", status_code=204, dependencies=[Auth])
async def mark(request: Request, trial_id: int, body: MarkEvent) -> None:
    """A hand mark: ``trial_start``, ``trial_end``, ``task_start``, ``task_end``, ``note``."""
    st = _state(request)
    lt = st.live_for(trial_id)
    if lt.run is not None:
        st.service.mark(lt.run, body)
    else:
        await _call(lt, "study_mark", body)


@router.post("/trials/{trial_id}/trigger", dependencies=[Auth])
async def trigger(request: Request, trial_id: int, body: Trigger) -> dict[str, Any]:
    """Trigger laser noise or a secondary task now; a task prompt goes to the session."""
    st = _state(request)
    lt = st.live_for(trial_id)
    if lt.run is not None:
        prompt = st.service.trigger(lt.run, body)
        if prompt is not None:
            send_prompt(lt.session, prompt)
    else:  # the worker sends the prompt to the session's clients
        prompt = await _call(lt, "study_trigger", body)
    return {"kind": body.kind, "prompt_id": None if prompt is None else prompt.get("id")}


@router.post("/sessions/{session_id}/loa", dependencies=[Auth])
async def session_loa(request: Request, session_id: str, body: LoaBody) -> dict[str, Any]:
    """The experimenter sets a live session's LOA (any mode). A ``stop`` latches like the
    operator's: it holds until a person (the operator or the experimenter) picks another LOA.
    The change (``loa_changed``, initiator ``system``) or refusal goes out with the next tick."""
    from ocu_server.switching import Initiator

    manager: SessionManager = request.app.state.manager
    session = manager.get(session_id)
    if session is None or session.closed:
        raise HTTPException(404, f"no live session {session_id!r}")
    trial = session.trial
    if trial is None:  # its engine runs in a worker process: ask it there
        from ocu_server.api.workers import RemoteSession

        assert isinstance(session, RemoteSession)
        try:
            loa, ok = await session.request_loa(body.loa)
        except LookupError:
            raise HTTPException(404, f"no live session {session_id!r}") from None
        return {"session": session_id, "loa": loa, "changed": ok}
    ok = trial.request_loa(trial.t, body.loa, Initiator.SYSTEM, person=True)
    return {"session": session_id, "loa": trial.loa.value, "changed": ok}


@router.get("/tlx-form", dependencies=[Auth])
async def tlx_form(request: Request) -> dict[str, Any]:
    return _state(request).service.tlx_form()


@router.post("/trials/{trial_id}/tlx", status_code=201)
async def submit_tlx(request: Request, trial_id: int, body: dict[str, Any],
                     authorization: Annotated[str | None, Header()] = None) -> TlxOut:
    """Store a finished trial's NASA-TLX (validated; one per trial). Token: the
    experimenter's, or the one-time token of that trial's ``tlx`` prompt."""
    st = _state(request)
    got = _bearer(authorization)
    lt = st.live.get(trial_id)
    ok = got is not None and (
        secrets.compare_digest(got.encode(), st.token.encode())
        or (lt is not None and secrets.compare_digest(got.encode(), lt.tlx_token.encode())))
    if not ok:
        raise _unauthorized()
    out = st.service.submit_tlx(trial_id, body)
    if lt is not None:
        lt.tlx = None  # stored: no more prompts to late joiners
        if isinstance(lt.session, RemoteSession):
            lt.session.tell("study_tlx", lt.session.id, None)
    return out


@router.get("/trials/{trial_id}/metrics", dependencies=[Auth])
async def metrics(request: Request, trial_id: int) -> dict[str, Any]:
    """Per-trial metrics from the stored log (JSON-ready)."""
    import json

    from ocu_server.experiment.store import to_json

    st = _state(request)
    if str(st.store.path) == ":memory:":
        result = st.service.metrics(trial_id)
    else:
        path = st.store.path

        def compute() -> Any:  # off the loop, on its own connection
            store = Store(path, recover=False, check_same_thread=False)
            try:
                return ExperimentService(store).metrics(trial_id)
            finally:
                store.close()

        result = await asyncio.to_thread(compute)
    out: dict[str, Any] = json.loads(to_json(result))
    return out


# -------------------------------------------------------------------------- wiring
async def _study_error(request: Request, exc: Exception) -> JSONResponse:
    assert isinstance(exc, StudyError)
    return JSONResponse({"code": exc.code, "message": exc.message},
                        status_code=status_for_error(exc))


def install_experimenter(app: FastAPI, settings: ServerSettings) -> ExperimentState:
    """Add the router, the StudyError handler and ``app.state.experiment``."""
    state = ExperimentState(settings)
    app.state.experiment = state
    app.add_exception_handler(StudyError, _study_error)
    app.include_router(router)
    return state
