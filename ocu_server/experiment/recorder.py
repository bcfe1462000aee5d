"""TrialRecorder: writes one trial's log (samples, events, task items and answers) to the Store
incrementally, committing at least every ``commit_every_s`` of simulated time AND every
``commit_every_wall_s`` of wall time, whichever comes first (the server runs in real time; a
kill loses at most the uncommitted tail).

Whoever runs the trial (server session or headless batch) calls, per tick::

    events = trial.step(inputs)
    recorder.record(trial.snapshot(), events)

and at the end ``recorder.finish("completed" | "aborted", reason)``.

With ``store=None`` (a batch worker, which never opens the study database) nothing is
committed: the whole log stays buffered and :meth:`TrialRecorder.take_rows` hands it over as
:class:`LogRows`, which the driver process writes with ``Store.append_log``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

from ocu_server.experiment.store import Store, TrialRecord, to_json
from ocu_server.tasks.mental_rotation import card_truth
from ocu_server.trial.types import Event, TrialState

__all__ = ["LogRows", "TrialRecorder", "sample_row"]


@dataclass(frozen=True)
class LogRows:
    """A buffered trial log in the row formats of ``Store.append_log`` (picklable)."""

    samples: list[tuple[Any, ...]]
    events: list[tuple[int, float, str, str]]
    task_items: list[tuple[Any, ...]]
    task_answers: list[tuple[Any, ...]]


def sample_row(state: TrialState) -> tuple[Any, ...]:
    """One ``samples`` row (order of :data:`SAMPLE_COLUMNS`) from a TrialState."""
    p, e, c, x = state.pose, state.pose_estimate, state.cmd, state.expert_cmd
    comms = state.comms
    return (state.tick, state.t, p.x, p.y, p.theta, e.x, e.y, e.theta, c.v, c.w,
            None if x is None else x.v, None if x is None else x.w, state.loa,
            state.error, state.error_ema, int(state.noise_active),
            ",".join(state.active_regions), None if comms is None else comms.get("latency_ms"),
            int(state.in_contact), int(state.collisions))


class TrialRecorder:
    """Buffers and commits one running trial's log. Not thread-safe: call from one thread."""

    def __init__(self, store: Store | None, trial_id: int, *, commit_every_s: float = 1.0,
                 commit_every_wall_s: float = 1.0, sample_every: int = 1,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        if store is not None:
            tr = store.get_trial(trial_id)
            if tr.status != "running":
                from ocu_server.experiment.errors import StudyError
                raise StudyError("bad_status",
                                 f"trial {trial_id} is {tr.status}; start it first")
        self.store = store
        self.trial_id = trial_id
        self.commit_every_s = commit_every_s
        self.commit_every_wall_s = commit_every_wall_s
        self.sample_every = max(1, int(sample_every))
        self._clock = wall_clock
        self._samples: list[tuple[Any, ...]] = []
        self._events: list[tuple[int, float, str, str]] = []
        self._items: list[tuple[Any, ...]] = []
        self._answers: list[tuple[Any, ...]] = []
        self._truth: dict[str, list[str]] = {}
        self._seq = 0
        self._last_t = 0.0
        self._last_commit_t = 0.0
        self._last_commit_wall = wall_clock()
        self._last_tick = -1
        self.samples_written = 0
        self.events_written = 0
        self.flushes = 0
        self.closed = False

    # -- feeding ----------------------------------------------------------------------------
    def record(self, state: TrialState, events: Sequence[Event] = ()) -> bool:
        """Log one tick (the state after it and its events); returns True when it committed."""
        self.add_events(events)
        if state.tick != self._last_tick and state.tick % self.sample_every == 0:
            self._samples.append(sample_row(state))
            self._last_tick = state.tick
        self._last_t = state.t
        return self.maybe_flush()

    def add_events(self, events: Sequence[Event]) -> None:
        """Log events (also ones outside a tick, e.g. an experimenter's trigger)."""
        for ev in events:
            self._add_event(ev.t, ev.type, ev.data)

    def mark(self, t: float, label: str, **data: Any) -> None:
        """An experimenter's hand mark (``trial_start``, ``task_start``, ``task_end``, ...)."""
        self._add_event(t, "mark", {"label": label, **data})

    def _add_event(self, t: float, type_: str, data: dict[str, Any]) -> None:
        self._events.append((self._seq, float(t), type_, to_json(data)))
        self._seq += 1
        if type_ == "task_prompt":
            self._on_prompt(t, data)
        elif type_ == "task_answer":
            self._on_answer(t, data)

    def _on_prompt(self, t: float, data: dict[str, Any]) -> None:
        content = data.get("content")
        pid, kind, region = str(data.get("id")), str(data.get("kind")), data.get("region")
        if not isinstance(content, dict):
            self._items.append((pid, kind, 0, t, region, "{}", None))
            return
        cards = content.get("cards")
        if kind == "mental_rotation" and isinstance(cards, list):
            truth: list[str] = [card_truth(c) for c in cards]
            self._truth[pid] = truth
            self._items.extend((pid, kind, i, t, region, to_json(c), truth[i])
                               for i, c in enumerate(cards))
        else:
            self._items.append((pid, kind, 0, t, region, to_json(content), None))

    def _on_answer(self, t: float, data: dict[str, Any]) -> None:
        pid = str(data.get("id"))
        ans = data.get("answer")
        if not isinstance(ans, dict):
            return
        truth = self._truth.get(pid)
        js = to_json(ans)
        if ans.get("end") is not None:
            self._answers.append((pid, None, t, "end", js, None))
        elif truth is not None and isinstance(ans.get("responses"), list):
            for i, r in enumerate(ans["responses"]):
                ok = None if i >= len(truth) else int(truth[i] == r)
                self._answers.append((pid, i, t, str(r), js, ok))
        elif truth is not None and "item" in ans:
            i = int(ans["item"])
            r = str(ans.get("response"))
            ok = None if not 0 <= i < len(truth) else int(truth[i] == r)
            self._answers.append((pid, i, t, r, js, ok))
        else:
            resp = ans.get("answer", ans.get("response"))
            self._answers.append((pid, 0, t, None if resp is None else str(resp), js, None))

    # -- committing -------------------------------------------------------------------------
    def maybe_flush(self) -> bool:
        if self.store is None:  # buffered: the caller takes the rows at the end
            return False
        due_sim = self._last_t - self._last_commit_t >= self.commit_every_s - 1e-9
        due_wall = self._clock() - self._last_commit_wall >= self.commit_every_wall_s
        if due_sim or due_wall:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Commit everything buffered (one transaction); no-op without a store."""
        if self.store is None:
            return
        if self._samples or self._events or self._items or self._answers:
            self.store.append_log(self.trial_id, self._samples, self._events, self._items,
                                  self._answers)
            self.samples_written += len(self._samples)
            self.events_written += len(self._events)
            self.flushes += 1
            self._samples, self._events, self._items, self._answers = [], [], [], []
        self._last_commit_t = self._last_t
        self._last_commit_wall = self._clock()

    def take_rows(self) -> LogRows:
        """Hand over (and forget) everything buffered since the last commit."""
        rows = LogRows(self._samples, self._events, self._items, self._answers)
        self._samples, self._events, self._items, self._answers = [], [], [], []
        return rows

    @property
    def last_t(self) -> float:
        """Simulated time (s) of the last recorded tick."""
        return self._last_t

    def finish(self, status: Literal["completed", "aborted"] = "completed",
               reason: str | None = None) -> TrialRecord:
        """Flush and end the trial in the store."""
        if self.store is None:
            raise ValueError("a recorder without a store has nothing to finish; take_rows()")
        self.flush()
        self.closed = True
        return self.store.finish_trial(self.trial_id, status, reason=reason,
                                       sim_time_s=self._last_t)
