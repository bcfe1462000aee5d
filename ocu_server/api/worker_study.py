"""A study trial (the experimenter's ``start``) in a worker process: its Trial ticks in an
:class:`~ocu_server.api.worker_engine.EngineSession` and its
:class:`~ocu_server.experiment.recorder.TrialRecorder` samples every tick here, as in-process;
only the database write is the front's (one writer, as with the batch executors).

Why the recorder runs in the worker (and not in the front from every tick's state): a tick's
``TrialState`` carries the laser scan and the global path (numpy arrays, ~30 kB pickled); the
front would unpickle that every tick (0.07 ms) and then record it (0.48 ms: scan and plan
encoding), where the rows of one recorder flush (~1 s: ~20 samples, decimated scans, plans,
events; ~0.5 kB per tick) cost it 0.02 ms per tick to unpickle and write
(``benchmarks/bench_study_worker.py headless``). The front writes them with
``Store.append_log``: the same rows the in-process recorder writes (same code, same schedule).

Order of a trial, the same steps as in-process (``experiment.session.start_built_trial`` and
``api.experimenter.start_trial``): ``create_study`` builds the Trial and answers the placements
(the front then marks the trial running in the store), ``start_study`` attaches the recorder
(baseline task triggered, construction events drained, the ``trial_start`` mark) and starts the
tick loop. At the end (route completed / time limit, the experimenter's abort, the session
closed) the last rows go out, then ``("study_end", sid, status, reason, sim_time_s)``, after
which the front ends the trial in the store (and sends the TLX prompt back: ``study_tlx``). A
session that fails sends what its recorder holds first, then ``failed``; the front stores the
trial ``incomplete`` with the reason. A worker that dies: the front has every ``rows`` message
sent before the death and stores the trial ``incomplete`` naming the worker.

Backpressure (``pipe.PipeLimits``): while the pipe is congested, flushed rows are held
here in order (never dropped) and sent once it drains; held longer than ``hold_s``, the trial
fails loudly (its rows still go out).
"""

from __future__ import annotations

import time
from collections import deque
from typing import TYPE_CHECKING, Any, cast

from ocu_server.api.pipe import Channel, PipeLimits
from ocu_server.api.session import send_prompt
from ocu_server.api.worker_engine import EngineSession
from ocu_server.experiment.recorder import LogRows, TrialRecorder
from ocu_server.experiment.service import ExperimentService, MarkEvent, Trigger
from ocu_server.experiment.session import PreparedTrial, TrialPlan, begin_recording
from ocu_server.trial.types import Event, TrialState

if TYPE_CHECKING:
    from ocu_server.experiment.store import Store

# The live operations (mark, trigger) touch only the Trial and its recorder, never the store.
_LIVE = ExperimentService(cast("Store", None))


class RowsHeldError(RuntimeError):
    """The front took no recorded rows for longer than ``PipeLimits.hold_s``."""


class StudyRunner:
    """The worker's side of one live study trial: tick listener, recorder, prompts."""

    def __init__(self, session: EngineSession, plan: TrialPlan, channel: Channel,
                 limits: PipeLimits) -> None:
        self.session, self.channel, self.limits = session, channel, limits
        self.sid = session.id
        trial = session.trial
        recorder = TrialRecorder(None, plan.record.id, recording=plan.study.recording,
                                 config=plan.config.model_dump(mode="json"), sink=self._sink)
        self.run = PreparedTrial(plan.record, plan.study, trial, recorder)
        begin_recording(plan, trial, recorder)  # as start_built_trial
        self.initial_prompts: list[dict[str, Any]] = (
            [e.data for e in trial.events if e.type == "task_prompt"]
            if self.run.is_baseline else [])
        self.prompts_sent = False
        self.ended = False
        self.tlx: dict[str, Any] | None = None
        self.tlx_sent_to: set[str] = set()
        self._held: deque[LogRows] = deque()
        self._held_since: float | None = None
        self.rows_sent = 0
        self.held_max = 0
        recorder.mark(trial.t, "trial_start", note="started from the console")

    # ------------------------------------------------------------------ rows to the front
    def _sink(self, rows: LogRows) -> None:
        """A recorder flush: send it, or hold it (in order) while the pipe is congested."""
        self._held.append(rows)
        self.held_max = max(self.held_max, len(self._held))
        self._drain()

    def _drain(self, force: bool = False) -> None:
        if not self._held:
            return
        if self.channel.congested and not force:
            if self._held_since is None:
                self._held_since = time.monotonic()
            return
        while self._held:
            self.channel.send(("rows", self.sid, self._held.popleft()))
            self.rows_sent += 1
        self._held_since = None

    # ------------------------------------------------------------------ the tick
    def on_tick(self, state: TrialState, events: list[Event]) -> None:
        """Record one tick; end the trial when it is done (as ``experimenter._on_tick``)."""
        s = self.session
        if self.ended:
            if self.tlx is not None and not set(s.clients) <= self.tlx_sent_to:
                self._send_tlx()  # a client that (re)joined after the end gets the TLX too
            return
        if self.initial_prompts and not self.prompts_sent and s.driver is not None:
            self.prompts_sent = True  # a baseline's task was opened before anyone connected
            for p in self.initial_prompts:
                self.send_prompt(p)
        self.run.recorder.record(state, events)
        self._drain()
        if self._held_since is not None and \
                time.monotonic() - self._held_since > self.limits.hold_s:
            raise RowsHeldError(
                f"the front took none of this trial's recorded rows for {self.limits.hold_s:g} s "
                f"(worker pipe over {self.limits.high} bytes): the trial fails rather than "
                "hold its log without bound; the rows recorded so far are kept")
        if self.run.done:
            self.end("completed", self.run.end_reason)

    def end(self, status: str, reason: str) -> float:
        """End the recording: the ``trial_end`` mark, the last rows, then ``study_end`` (the
        front ends the trial in the store); returns the trial's simulated time (s)."""
        if self.ended:
            raise _bad_status(f"trial {self.run.record.id} has ended")
        self.ended = True
        rec = self.run.recorder
        rec.mark(self.run.trial.t, "trial_end", note=reason)
        rec.close_rows()
        self._drain(force=True)
        self.channel.send(("study_end", self.sid, status, reason, rec.last_t))
        return rec.last_t

    def on_failed(self, _s: Any) -> None:
        """The session failed (a fail listener, before ``failed`` goes out): what the recorder
        holds goes to the front first."""
        if not self.ended:
            self.ended = True
            self.run.recorder.close_rows()
            self._drain(force=True)

    # ------------------------------------------------------------------ the experimenter
    def mark(self, body: MarkEvent) -> None:
        if self.ended:
            raise _bad_status(f"trial {self.run.record.id} has ended")
        _LIVE.mark(self.run, body)

    def trigger(self, body: Trigger) -> dict[str, Any] | None:
        """Noise or a task now (``ExperimentService.trigger``); the prompt goes to the clients
        from here and back to the front."""
        if self.ended:
            raise _bad_status(f"trial {self.run.record.id} has ended")
        prompt = _LIVE.trigger(self.run, body)
        if prompt is not None:
            self.send_prompt(prompt)
        return prompt

    def abort(self, reason: str) -> float:
        """The experimenter's abort (``ExperimentService.abort``: mark, last rows, aborted)."""
        return self.end("aborted", reason)

    def set_tlx(self, prompt: dict[str, Any] | None) -> None:
        """The TLX prompt the front made when the trial was completed (None: stored)."""
        self.tlx = prompt
        if prompt is not None:
            self._send_tlx()

    # ------------------------------------------------------------------ prompts
    def send_prompt(self, prompt: dict[str, Any]) -> None:
        send_prompt(self.session, prompt)

    def _send_tlx(self) -> None:
        if self.tlx is not None:
            self.tlx_sent_to |= send_prompt(self.session, self.tlx, self.tlx_sent_to)


def _bad_status(message: str) -> Exception:
    from ocu_server.experiment.errors import StudyError

    return StudyError("bad_status", message)
