"""TrialRecorder: writes one trial's log (samples, events, task items and answers) to the Store
incrementally, committing at least every ``commit_every_s`` of simulated time AND every
``commit_every_wall_s`` of wall time, whichever comes first (the server runs in real time; a
kill loses at most the uncommitted tail).

Whoever runs the trial (server session or headless batch) calls, per tick::

    events = trial.step(inputs)
    recorder.record(trial.snapshot(), events)

and at the end ``recorder.finish("completed" | "aborted", reason)``.

Besides samples and events it keeps the robot's laser scans (decimated) and the global plan
when it changes, as :class:`~ocu_server.experiment.scans.RecordingConfig` says (``recording``
of the study; both on by default). Scans and plans are committed with the samples of the same
flush, in the same transaction.

With ``store=None`` (a batch worker, which never opens the study database) nothing is
committed: the whole log stays buffered and :meth:`TrialRecorder.take_rows` hands it over as
:class:`LogRows`, which the driver process writes with ``Store.append_log``.

With ``sink`` instead of a store (a live study trial in a server worker process, whose front
process writes the database) each flush, on the same schedule as with a store, hands its rows
to ``sink(LogRows)``; :meth:`TrialRecorder.close_rows` is the sink's :meth:`finish`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ocu_server.experiment.scans import RecordingConfig, encode_plan, encode_ranges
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
    scans: list[tuple[Any, ...]] = field(default_factory=list)
    plans: list[tuple[Any, ...]] = field(default_factory=list)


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
                 wall_clock: Callable[[], float] = time.monotonic,
                 recording: RecordingConfig | None = None,
                 config: dict[str, Any] | None = None,
                 sink: Callable[[LogRows], None] | None = None) -> None:
        tr: TrialRecord | None = None
        if store is not None:
            tr = store.get_trial(trial_id)
            if tr.status != "running":
                from ocu_server.experiment.errors import StudyError
                raise StudyError("bad_status",
                                 f"trial {trial_id} is {tr.status}; start it first")
        self.store = store
        self.sink = None if store is not None else sink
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
        self.recording = recording if recording is not None else RecordingConfig()
        # the trial's config: the stored one, or (no store: a batch worker) the one given
        cfg = (tr.config if tr is not None else config) or {}
        laser = cfg.get("laser") or {}
        self._range_min = float(laser.get("range_min", 0.0))
        self._scans: list[tuple[Any, ...]] = []
        self._plans: list[tuple[Any, ...]] = []
        self._last_scan_t: float | None = None
        self._last_plan_version: int | None = None
        self._last_plan_t = -math.inf
        self._pending_plan: tuple[Any, ...] | None = None
        # (shape, float64 bytes) of the last encoded plan and its blob
        self._plan_cache: tuple[tuple[tuple[int, ...], bytes], bytes] | None = None
        self.scans_written = 0
        self.plans_written = 0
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
        if self.recording.scans:
            self._record_scan(state)
        if self.recording.plans:
            self._record_plan(state)
        return self.maybe_flush()

    def _record_scan(self, state: TrialState) -> None:
        sc = state.scan
        if sc is None or sc.t == self._last_scan_t:
            return
        rate = self.recording.scan_rate_hz
        if (rate is not None and self._last_scan_t is not None
                and sc.t - self._last_scan_t < 1.0 / rate - 1e-9):
            return
        step = self.recording.scan_beam_step
        lp = sc.laser_pose
        self._scans.append((state.tick, sc.t, lp.x, lp.y, lp.theta, sc.angle_min,
                            sc.angle_increment * step, self._range_min, sc.range_max,
                            encode_ranges(sc.ranges, sc.range_max, step)))
        self._last_scan_t = sc.t

    def _record_plan(self, state: TrialState) -> None:
        if state.path_version != self._last_plan_version:
            self._last_plan_version = state.path_version
            # Kept raw (its bytes: the navigator owns the array) and encoded only when it is
            # stored, and then only when its points differ from the last encoded plan's: the
            # simplification (Douglas-Peucker, ~8 ms for a 1300-point path) was the
            # recorder's largest cost, and the version counts the expert's re-extractions
            # too, so most stored plans repeat the previous one point for point.
            path = None
            if state.path is not None:
                arr = np.ascontiguousarray(state.path, dtype=np.float64)
                path = (arr.shape, arr.tobytes())
            self._pending_plan = (state.tick, state.t, state.path_version, path)
        if (self._pending_plan is not None
                and state.t - self._last_plan_t >= self.recording.plan_min_interval_s - 1e-9):
            self._plans.append(self._encoded(self._pending_plan))
            self._last_plan_t = state.t
            self._pending_plan = None

    def _encoded(self, pending: tuple[Any, ...]) -> tuple[Any, ...]:
        """A pending plan as its ``plans`` row (the path packed by :func:`encode_plan`; the
        same points as the previous encoded plan reuse its blob)."""
        tick, t, version, path = pending
        if path is None:
            return (tick, t, version, b"")
        if self._plan_cache is None or self._plan_cache[0] != path:
            shape, raw = path
            arr = np.frombuffer(raw, dtype=np.float64).reshape(shape)
            self._plan_cache = (path, encode_plan(arr, self.recording.plan_tolerance_m))
        return (tick, t, version, self._plan_cache[1])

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
        if self.store is None and self.sink is None:  # buffered: the caller takes the rows
            return False
        due_sim = self._last_t - self._last_commit_t >= self.commit_every_s - 1e-9
        due_wall = self._clock() - self._last_commit_wall >= self.commit_every_wall_s
        if due_sim or due_wall:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Commit everything buffered (one transaction; or hand it to the sink); no-op
        without a store or sink."""
        if self.store is None and self.sink is None:
            return
        if self._samples or self._events or self._items or self._answers or self._scans \
                or self._plans:
            if self.store is not None:
                self.store.append_log(self.trial_id, self._samples, self._events, self._items,
                                      self._answers, scans=self._scans, plans=self._plans)
            elif self.sink is not None:
                self.sink(LogRows(self._samples, self._events, self._items, self._answers,
                                  self._scans, self._plans))
            self.samples_written += len(self._samples)
            self.events_written += len(self._events)
            self.scans_written += len(self._scans)
            self.plans_written += len(self._plans)
            self.flushes += 1
            self._samples, self._events, self._items, self._answers = [], [], [], []
            self._scans, self._plans = [], []
        self._last_commit_t = self._last_t
        self._last_commit_wall = self._clock()

    def take_rows(self) -> LogRows:
        """Hand over (and forget) everything buffered since the last commit, with the last
        pending plan (the trial is over when a batch worker calls this)."""
        if self._pending_plan is not None:
            self._plans.append(self._encoded(self._pending_plan))
            self._pending_plan = None
        rows = LogRows(self._samples, self._events, self._items, self._answers,
                       self._scans, self._plans)
        self._samples, self._events, self._items, self._answers = [], [], [], []
        self._scans, self._plans = [], []
        return rows

    def close_rows(self) -> None:
        """Flush everything with the last pending plan (even if it came sooner than the
        interval) and close; the owner of the store then ends the trial (``finish`` with a
        store, the server's front process with a sink)."""
        if self._pending_plan is not None:
            self._plans.append(self._encoded(self._pending_plan))
            self._pending_plan = None
        self.flush()
        self.closed = True

    @property
    def last_t(self) -> float:
        """Simulated time (s) of the last recorded tick."""
        return self._last_t

    def finish(self, status: Literal["completed", "aborted"] = "completed",
               reason: str | None = None) -> TrialRecord:
        """Flush (with the last plan, even if it came sooner than the interval) and end the
        trial in the store."""
        if self.store is None:
            raise ValueError("a recorder without a store has nothing to finish; take_rows()")
        self.close_rows()
        return self.store.finish_trial(self.trial_id, status, reason=reason,
                                       sim_time_s=self._last_t)
