"""Batch studies: every simulated participant of a study run headless, in parallel.

:func:`run_batch` (``ocu-sim batch``) creates or opens the study in the store, registers the
simulated participants ``SIM01..SIMnn`` (participant ``i`` is the population draw
``PopulationModel.sample(participant_seed(seed, i))``), and hands one job per participant to an
:class:`~ocu_server.experiment.executor.Executor`. A job runs that participant's trials in
their counterbalanced order (training attempts, baseline, conditions, exactly as
:meth:`Store.next_trial` plans them) as fast as the CPU allows.

SQLite writes — each worker writes its own trials. A participant's trials must run in order
(a failed training attempt plans the next one), so the job needs the store between trials
anyway. The recorder buffers the whole trial in memory and commits the log in ONE transaction
at the end (``commit_every_s`` = infinity), so a trial is written completely or not at all:
start (1 transaction), log (1), finish (1), TLX (1). WAL mode lets the parent read progress
while at most ``workers`` processes write a few large transactions each (SQLite's busy
timeout serialises them). A killed worker leaves its trial ``running``; the next open of the
store marks it ``incomplete`` and :func:`run_batch` retries it (resumable).

Determinism: each trial's seed comes from the study seed and the trial's place in the plan
(:func:`~ocu_server.experiment.session.trial_seed`), each operator's stream from that seed, and
participants are registered by the parent in index order, so the metrics do not depend on the
number of workers or on scheduling (only trial ids of retried attempts may differ).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np

from ocu_server.arena import Arena
from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.executor import Executor, default_executor
from ocu_server.experiment.session import prepare_trial
from ocu_server.experiment.simulated import TaskAnsweringOperator, TlxMode, save_simulated_tlx
from ocu_server.experiment.store import Store, TrialRecord
from ocu_server.experiment.study import StudyDefinition
from ocu_server.operators.base import Operator
from ocu_server.operators.params import OperatorParams
from ocu_server.operators.population import PopulationModel, participant_seed
from ocu_server.trial.types import Event

__all__ = ["BatchResult", "ParticipantResult", "ProgressBar", "run_batch", "run_participant"]

_NO_COMMIT = math.inf
"""Recorder commit period: the whole trial log is committed once, at the end."""


@dataclass(frozen=True)
class ParticipantResult:
    """What one participant job did: trials run (ids, in order), sim and CPU time (s)."""

    code: str
    trial_ids: list[int]
    sim_time_s: float
    cpu_s: float


@dataclass
class BatchResult:
    """A finished batch: the study, its participants' results, wall and CPU time (s)."""

    study: str
    db: Path
    participants: list[ParticipantResult] = field(default_factory=list)
    wall_s: float = 0.0

    @property
    def trials(self) -> int:
        return sum(len(p.trial_ids) for p in self.participants)

    @property
    def cpu_s(self) -> float:
        """CPU time of the participant jobs (s, summed over workers)."""
        return sum(p.cpu_s for p in self.participants)

    @property
    def sim_time_s(self) -> float:
        return sum(p.sim_time_s for p in self.participants)


class ProgressBar:
    """A plain one-line progress bar on a text stream (``\\r`` updates; tqdm is not needed)."""

    def __init__(self, total: int, label: str = "batch", stream: TextIO | None = None,
                 width: int = 24) -> None:
        self.total, self.label, self.width = max(total, 1), label, width
        self.stream = sys.stderr if stream is None else stream
        self._t0 = time.monotonic()

    def update(self, done: int, note: str = "") -> None:
        frac = min(done / self.total, 1.0)
        fill = round(frac * self.width)
        el = time.monotonic() - self._t0
        eta = f"{el / frac - el:4.0f}s" if frac > 0 else "   ?"
        self.stream.write(f"\r{self.label} [{'#' * fill}{'.' * (self.width - fill)}] "
                          f"{done}/{self.total} {el:5.0f}s eta {eta} {note}")
        self.stream.flush()

    def close(self) -> None:
        self.stream.write("\n")
        self.stream.flush()


def _operator_for(kind: str, arena: Arena, record: TrialRecord, params: OperatorParams,
                  rng: np.random.Generator) -> Operator:
    from ocu_server.operators.human import HumanOperator
    from ocu_server.operators.waypoints import IdleOperator
    from ocu_server.trial.runner import make_operator

    if record.kind == "baseline":  # the task alone: nothing to drive
        return TaskAnsweringOperator(IdleOperator(arena), arena, rng, attention=params.attention)
    if kind == "human":  # answers its own task prompts (attention model)
        return HumanOperator(arena, params, rng)
    return TaskAnsweringOperator(make_operator(kind, arena, int(rng.integers(2**31))),
                                 arena, rng, attention=params.attention)


def _next_or_retry(store: Store, study: str, code: str) -> TrialRecord | None:
    """The participant's next planned trial; an ``incomplete`` trial (a killed worker) in an
    undone slot is retried first."""
    nxt = store.next_trial(study, code)
    if nxt is not None:
        return nxt
    trials = store.list_trials(study, code)
    for slot in sorted({t.order_index for t in trials}):
        attempts = [t for t in trials if t.order_index == slot]
        if any(a.status == "completed" and (a.kind != "training" or a.passed)
               for a in attempts):
            continue
        last = attempts[-1]
        if last.status == "incomplete":
            return store.retry_trial(last.id)
        return None
    return None


def run_participant(db: str, study: str, code: str, params_json: str,
                    operator: str = "human", tlx: TlxMode = "model") -> ParticipantResult:
    """One participant job (runs in a worker process): all their remaining trials in order,
    each written to the store ``db`` by this process (see the module docstring)."""
    cpu0 = time.process_time()
    params = OperatorParams.model_validate_json(params_json)
    ids: list[int] = []
    sim = 0.0
    with Store(db) as store:
        while (tr := _next_or_retry(store, study, code)) is not None:
            run = prepare_trial(store, tr.id, simulated=True,
                                recorder_kwargs={"commit_every_s": _NO_COMMIT,
                                                 "commit_every_wall_s": _NO_COMMIT})
            seed = int(run.record.seed or 0)
            rng = np.random.default_rng(np.random.SeedSequence([seed, 0xBA7C]))
            op_rng, _unused = rng.spawn(2)  # (the second stream was the old random TLX's)
            op = _operator_for(operator, run.trial.arena, run.record, params, op_rng)
            events: list[Event] = list(run.trial.events)
            while not run.done:
                inp = op.act(run.trial.snapshot(), events)
                events = run.trial.step(inp)
                run.recorder.record(run.trial.snapshot(), events)
            done = run.recorder.finish("completed", run.end_reason)
            save_simulated_tlx(store, done.id, tlx)
            ids.append(done.id)
            sim += float(done.sim_time_s or 0.0)
    return ParticipantResult(code, ids, sim, time.process_time() - cpu0)


def _open_study(store: Store, definition: StudyDefinition) -> StudyDefinition:
    try:
        existing = store.get_study(definition.name).definition
    except StudyError:
        store.create_study(definition)
        return definition
    if existing != definition:
        raise StudyError("study_exists", f"study {definition.name!r} exists in {store.path} "
                         "with a different definition (or seed); use another name or database")
    return existing


def _finished(store: Store, study: str) -> int:
    row = store.conn.execute(
        "SELECT COUNT(*) FROM trials t JOIN studies s ON s.id = t.study_id "
        "WHERE s.name = ? AND t.status IN ('completed', 'aborted')", (study,)).fetchone()
    return int(row[0])


def run_batch(db: str | Path, definition: StudyDefinition, participants: int, *,
              seed: int | None = None, executor: Executor | None = None, workers: int = 1,
              population: PopulationModel | None = None, operator: str = "human",
              prefix: str = "SIM", progress: ProgressBar | None = None, tlx: TlxMode = "model",
              on_done: Callable[[ParticipantResult], None] | None = None,
              poll_s: float = 0.5) -> BatchResult:
    """Run ``participants`` simulated participants of ``definition`` into the store ``db``.

    ``seed`` (None = the definition's) becomes the study seed: it seeds the trials and the
    population draws. ``tlx``: "model" (the workload model) or "none" (TLX missing) for the
    simulated participants' NASA-TLX. ``executor`` None = :func:`default_executor`
    ``(workers)``. Participants already registered (same code) continue where they stopped.
    Returns when all are done.
    """
    if participants < 1:
        raise StudyError("bad_batch", f"--participants must be >= 1, got {participants}")
    if str(db) == ":memory:":
        raise StudyError("bad_batch", "a batch needs a database file (workers share it)")
    if seed is not None:
        definition = definition.model_copy(update={"seed": int(seed)})
    pop = population or PopulationModel()
    t0 = time.monotonic()
    db_path = Path(db).expanduser()
    with Store(db_path) as store:
        d = _open_study(store, definition)
        have = {p.code: p for p in store.list_participants(d.name)}
        codes = []
        for i in range(participants):
            code = f"{prefix}{i + 1:02d}"
            if code not in have:
                have[code] = store.register_participant(d.name, code)
            codes.append(code)
        jobs = [(code, pop.sample(participant_seed(d.seed, have[code].index)).model_dump_json())
                for code in codes]
        total = sum(1 for code in codes for t in store.list_trials(d.name, code)
                    if t.status == "planned")
        n0 = _finished(store, d.name)
        own = executor is None
        ex = default_executor(workers) if executor is None else executor
        result = BatchResult(d.name, db_path)
        try:
            futures = [ex.submit(run_participant, str(db_path), d.name, code, pj, operator, tlx)
                       for code, pj in jobs]
            pending: set[Future[ParticipantResult]] = set(futures)
            while pending:
                done, pending = wait(pending, timeout=poll_s, return_when=FIRST_COMPLETED)
                for fut in done:
                    res = fut.result()
                    result.participants.append(res)
                    if on_done is not None:
                        on_done(res)
                if progress is not None:
                    n = _finished(store, d.name) - n0
                    progress.total = max(progress.total, total, n)
                    progress.update(n, f"{len(futures) - len(pending)}/{len(futures)} "
                                       "participants")
        finally:
            if own:
                ex.close()
        result.participants.sort(key=lambda p: p.code)
        result.wall_s = time.monotonic() - t0
    return result
