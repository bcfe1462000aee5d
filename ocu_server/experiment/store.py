"""Crash-safe experiment storage in SQLite (stdlib ``sqlite3``, WAL journal).

Schema versioning: ``PRAGMA user_version`` = number of applied migrations (:data:`MIGRATIONS`,
applied in order, each in one transaction). Every logical operation (create a study, register a
participant with their planned trials, start/finish a trial, one recorder flush, one
questionnaire) is one transaction: it is written completely or not at all, and a refused
operation raises :class:`StudyError` before anything is written.

Crash safety: WAL with ``synchronous=NORMAL`` keeps every committed transaction through a
process kill. A trial found ``running`` on open whose owner process is gone is marked
``incomplete`` (never dropped); its log up to the last commit is kept. Whether the owner is
gone can only be known on the owner's own host: a running trial of ANOTHER host is never
marked automatically (a quiet heartbeat does not mean a dead process — a paused trial, a long
transaction, clock skew); it is listed in :attr:`Store.foreign_running` and can be ended
explicitly with :meth:`Store.recover_trial`. (Batch workers never own trials: only the
driver process writes, see ``experiment.batch``.)

Times: ``t`` columns are simulated seconds from trial start; ``*_at`` columns are wall-clock
UTC ISO-8601 strings (bookkeeping only).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import socket
import sqlite3
import time
import uuid
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
import platformdirs

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.scans import ScanRecord, decode_plan, decode_ranges
from ocu_server.experiment.study import StudyDefinition, check_participant_code, parse_study
from ocu_server.tasks.tlx import TlxError, TlxScore, parse_tlx

__all__ = [
    "DB_FILENAME",
    "MIGRATIONS",
    "PLAN_COLUMNS",
    "SAMPLE_COLUMNS",
    "SCAN_COLUMNS",
    "TRIAL_STATUSES",
    "ParticipantRecord",
    "Store",
    "StudyRecord",
    "TrialLog",
    "TrialRecord",
    "default_db_path",
    "to_json",
]

DB_FILENAME = "ocu-sim.sqlite3"
TRIAL_STATUSES = ("planned", "running", "completed", "aborted", "incomplete")
TrialStatus = Literal["planned", "running", "completed", "aborted", "incomplete"]

SAMPLE_COLUMNS: tuple[str, ...] = (
    "tick", "t", "x", "y", "theta", "est_x", "est_y", "est_theta", "cmd_v", "cmd_w",
    "expert_v", "expert_w", "loa", "error", "error_ema", "noise", "region", "comms_delay_ms",
    "in_contact", "collisions")

MIGRATIONS: tuple[str, ...] = (
    # 1: the initial schema.
    """
    CREATE TABLE studies (
        id INTEGER PRIMARY KEY,
        name TEXT NOT NULL UNIQUE,
        definition_json TEXT NOT NULL,
        created_at TEXT NOT NULL
    );
    CREATE TABLE participants (
        id INTEGER PRIMARY KEY,
        study_id INTEGER NOT NULL REFERENCES studies(id),
        code TEXT NOT NULL,
        idx INTEGER NOT NULL,
        created_at TEXT NOT NULL,
        UNIQUE (study_id, code),
        UNIQUE (study_id, idx)
    );
    CREATE TABLE trials (
        id INTEGER PRIMARY KEY,
        study_id INTEGER NOT NULL REFERENCES studies(id),
        participant_id INTEGER NOT NULL REFERENCES participants(id),
        kind TEXT NOT NULL CHECK (kind IN ('training', 'baseline', 'condition')),
        condition TEXT NOT NULL,
        order_index INTEGER NOT NULL,
        attempt INTEGER NOT NULL DEFAULT 1,
        status TEXT NOT NULL DEFAULT 'planned'
            CHECK (status IN ('planned', 'running', 'completed', 'aborted', 'incomplete')),
        simulated INTEGER NOT NULL DEFAULT 0,
        seed INTEGER,
        arena TEXT NOT NULL,
        config_json TEXT,
        placements_json TEXT,
        passed INTEGER,
        end_reason TEXT,
        sim_time_s REAL,
        owner TEXT,
        heartbeat_at REAL,
        started_at TEXT,
        ended_at TEXT,
        UNIQUE (participant_id, order_index, attempt)
    );
    CREATE INDEX trials_by_participant ON trials (participant_id, order_index);
    CREATE TABLE events (
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        seq INTEGER NOT NULL,
        t REAL NOT NULL,
        type TEXT NOT NULL,
        data_json TEXT NOT NULL,
        PRIMARY KEY (trial_id, seq)
    ) WITHOUT ROWID;
    CREATE TABLE samples (
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        tick INTEGER NOT NULL,
        t REAL NOT NULL,
        x REAL, y REAL, theta REAL,
        est_x REAL, est_y REAL, est_theta REAL,
        cmd_v REAL, cmd_w REAL,
        expert_v REAL, expert_w REAL,
        loa TEXT NOT NULL,
        error REAL, error_ema REAL,
        noise INTEGER NOT NULL,
        region TEXT NOT NULL,
        comms_delay_ms REAL,
        in_contact INTEGER NOT NULL,
        collisions INTEGER NOT NULL,
        PRIMARY KEY (trial_id, tick)
    ) WITHOUT ROWID;
    CREATE TABLE task_items (
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        prompt_id TEXT NOT NULL,
        kind TEXT NOT NULL,
        item_index INTEGER NOT NULL,
        t_prompt REAL NOT NULL,
        region TEXT,
        content_json TEXT NOT NULL,
        truth TEXT,
        PRIMARY KEY (trial_id, prompt_id, item_index)
    ) WITHOUT ROWID;
    CREATE TABLE task_answers (
        id INTEGER PRIMARY KEY,
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        prompt_id TEXT NOT NULL,
        item_index INTEGER,
        t REAL NOT NULL,
        response TEXT,
        answer_json TEXT NOT NULL,
        correct INTEGER
    );
    CREATE INDEX task_answers_by_trial ON task_answers (trial_id, prompt_id);
    CREATE TABLE questionnaires (
        id INTEGER PRIMARY KEY,
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        kind TEXT NOT NULL,
        answers_json TEXT NOT NULL,
        raw REAL,
        weighted REAL,
        created_at TEXT NOT NULL,
        UNIQUE (trial_id, kind)
    );
    """,
    # 2: recorded laser scans and global plans (ocu_server.experiment.scans packs the blobs).
    # Rowid tables: their rows (about 0.5 kB) are too big for WITHOUT ROWID to pay.
    """
    CREATE TABLE scans (
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        tick INTEGER NOT NULL,
        t REAL NOT NULL,
        laser_x REAL NOT NULL, laser_y REAL NOT NULL, laser_theta REAL NOT NULL,
        angle_min REAL NOT NULL,
        angle_increment REAL NOT NULL,
        range_min REAL NOT NULL,
        range_max REAL NOT NULL,
        ranges_cm BLOB NOT NULL,
        UNIQUE (trial_id, tick)
    );
    CREATE TABLE plans (
        trial_id INTEGER NOT NULL REFERENCES trials(id),
        tick INTEGER NOT NULL,
        t REAL NOT NULL,
        version INTEGER NOT NULL,
        points_f32 BLOB NOT NULL,
        UNIQUE (trial_id, tick)
    );
    """,
)

SCAN_COLUMNS: tuple[str, ...] = (
    "tick", "t", "laser_x", "laser_y", "laser_theta", "angle_min", "angle_increment",
    "range_min", "range_max", "ranges_cm")
"""A ``scans`` row (after ``trial_id``); ``ranges_cm`` from :func:`scans.encode_ranges`."""
PLAN_COLUMNS: tuple[str, ...] = ("tick", "t", "version", "points_f32")
"""A ``plans`` row (after ``trial_id``); ``points_f32`` from :func:`scans.encode_plan`."""


def default_db_path() -> Path:
    """``<user data dir>/ocu-sim/ocu-sim.sqlite3`` (platformdirs)."""
    return Path(platformdirs.user_data_dir("ocu-sim")) / DB_FILENAME


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, set | frozenset | tuple):
        return list(o)
    if hasattr(o, "model_dump"):
        return o.model_dump(mode="json")
    if hasattr(o, "value"):
        return o.value
    if hasattr(o, "_asdict"):
        return o._asdict()
    raise TypeError(f"not JSON-serialisable: {type(o).__name__}")


def to_json(o: Any) -> str:
    """Compact JSON; numpy scalars/arrays, enums and pydantic models allowed; NaN -> null."""
    return json.dumps(_clean(o), default=_jsonable, separators=(",", ":"), allow_nan=False)


def _clean(o: Any) -> Any:
    if isinstance(o, float) and not math.isfinite(o):
        return None
    if isinstance(o, dict):
        return {str(k): _clean(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_clean(v) for v in o]
    return o


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


_PROCESS_TOKEN = uuid.uuid4().hex[:12]
"""Tells this process apart from a later one that reuses its pid (e.g. pid 1 in a container)."""


def _owner() -> str:
    return f"{os.getpid()}@{socket.gethostname()}#{_PROCESS_TOKEN}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# -- records --------------------------------------------------------------------------------
@dataclass(frozen=True)
class StudyRecord:
    id: int
    name: str
    definition: StudyDefinition
    created_at: str


@dataclass(frozen=True)
class ParticipantRecord:
    id: int
    study_id: int
    code: str
    index: int
    created_at: str


@dataclass(frozen=True)
class TrialRecord:
    id: int
    study_id: int
    participant_id: int
    participant: str
    kind: str
    condition: str
    order_index: int
    attempt: int
    status: str
    simulated: bool
    seed: int | None
    arena: str
    config: dict[str, Any] | None
    placements: dict[str, Any] | None
    passed: bool | None
    end_reason: str | None
    sim_time_s: float | None
    started_at: str | None
    ended_at: str | None

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass
class TrialLog:
    """Everything recorded for one trial (what metrics are computed from).

    ``samples`` maps each column of :data:`SAMPLE_COLUMNS` to a numpy array (time order).
    """

    trial: TrialRecord
    events: list[dict[str, Any]]          # {"seq", "t", "type", **data}
    samples: dict[str, np.ndarray[Any, Any]]
    task_items: list[dict[str, Any]]      # {"prompt_id", "kind", "item_index", "t_prompt", ...}
    task_answers: list[dict[str, Any]]    # {"prompt_id", "item_index", "t", "response", ...}
    questionnaires: dict[str, dict[str, Any]]  # kind -> {"answers", "raw", "weighted"}


_TRIAL_SELECT = """
SELECT t.id, t.study_id, t.participant_id, p.code, t.kind, t.condition, t.order_index,
       t.attempt, t.status, t.simulated, t.seed, t.arena, t.config_json, t.placements_json,
       t.passed, t.end_reason, t.sim_time_s, t.started_at, t.ended_at
FROM trials t JOIN participants p ON p.id = t.participant_id
"""


def _trial_from_row(r: Sequence[Any]) -> TrialRecord:
    return TrialRecord(
        id=r[0], study_id=r[1], participant_id=r[2], participant=r[3], kind=r[4],
        condition=r[5], order_index=r[6], attempt=r[7], status=r[8], simulated=bool(r[9]),
        seed=r[10], arena=r[11], config=None if r[12] is None else json.loads(r[12]),
        placements=None if r[13] is None else json.loads(r[13]),
        passed=None if r[14] is None else bool(r[14]), end_reason=r[15], sim_time_s=r[16],
        started_at=r[17], ended_at=r[18])


# -- the store ------------------------------------------------------------------------------
class Store:
    """One experiment database. Thread use: one Store per thread, or pass
    ``check_same_thread=False`` and serialise the calls yourself (e.g. under the tick lock).

    ``path``: file path, None = :func:`default_db_path`, ``":memory:"`` for tests.
    On open, migrations are applied and orphaned ``running`` trials of this host become
    ``incomplete`` (their ids are in :attr:`recovered`); running trials owned by other hosts
    are left alone (ids in :attr:`foreign_running`).
    """

    def __init__(self, path: str | Path | None = None, *, recover: bool = True,
                 check_same_thread: bool = True) -> None:
        p = default_db_path() if path is None else path
        if str(p) != ":memory:":
            Path(p).expanduser().parent.mkdir(parents=True, exist_ok=True)
            p = Path(p).expanduser()
        self.path = p
        try:
            self.conn = sqlite3.connect(str(p), isolation_level=None, timeout=10.0,
                                        check_same_thread=check_same_thread)
            self.conn.execute("PRAGMA journal_mode=WAL")
            self.conn.execute("PRAGMA synchronous=NORMAL")
            self.conn.execute("PRAGMA foreign_keys=ON")
            self._migrate()
        except sqlite3.DatabaseError as exc:
            raise StudyError("db", f"{p}: cannot open the database: {exc}") from exc
        self.foreign_running: list[int] = []
        self.recovered: list[int] = self.recover_running() if recover else []

    # -- plumbing -----------------------------------------------------------------------------
    def close(self) -> None:
        self.conn.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """BEGIN IMMEDIATE ... COMMIT; ROLLBACK on any exception (nothing half-written)."""
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            yield self.conn
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        self.conn.execute("COMMIT")

    @property
    def schema_version(self) -> int:
        return int(self.conn.execute("PRAGMA user_version").fetchone()[0])

    def _migrate(self) -> None:
        version = self.schema_version
        if version > len(MIGRATIONS):
            raise StudyError("db", f"{self.path}: schema version {version} is newer than this "
                             f"ocu-sim ({len(MIGRATIONS)}); upgrade ocu-sim")
        for i in range(version, len(MIGRATIONS)):
            with self.transaction() as c:
                for stmt in MIGRATIONS[i].split(";"):
                    if stmt.strip():
                        c.execute(stmt)
                c.execute(f"PRAGMA user_version = {i + 1}")

    def integrity_check(self) -> str:
        return str(self.conn.execute("PRAGMA integrity_check").fetchone()[0])

    def recover_running(self, force: bool = False) -> list[int]:
        """Mark ``running`` trials of this host whose owner process is gone (or all trials,
        of any host, with ``force``) as ``incomplete``; returns their ids. Running trials of
        other hosts are kept (see the module docstring) and listed in
        :attr:`foreign_running`."""
        rows = self.conn.execute(
            "SELECT id, owner FROM trials WHERE status = 'running'").fetchall()
        host = socket.gethostname()
        dead: list[int] = []
        foreign: list[int] = []
        for tid, owner in rows:
            pid_s, _, rest = str(owner or "0@").partition("@")
            own_host, _, token = rest.partition("#")
            pid = int(pid_s) if pid_s.isdigit() else 0
            if force:
                gone = True
            elif own_host == host and pid == os.getpid():
                gone = token != _PROCESS_TOKEN  # our pid, but an earlier process's trial
            elif own_host == host:
                gone = not _pid_alive(pid)
            else:  # another host: its process may well be running; never guess
                gone = False
                foreign.append(int(tid))
            if gone:
                dead.append(int(tid))
        self.foreign_running = foreign
        if dead:
            with self.transaction() as c:
                c.executemany(
                    "UPDATE trials SET status = 'incomplete', ended_at = ?, end_reason = "
                    "COALESCE(end_reason, 'interrupted: found running when the database was "
                    "opened') WHERE id = ? AND status = 'running'",
                    [(_now(), tid) for tid in dead])
        return dead

    def recover_trial(self, trial_id: int,
                      reason: str = "interrupted: marked incomplete by hand") -> TrialRecord:
        """Mark one ``running`` trial ``incomplete`` (e.g. a trial of another host known to be
        dead); its log so far is kept and it can be retried."""
        tr = self.get_trial(trial_id)
        if tr.status != "running":
            raise StudyError("bad_status", f"trial {trial_id} is {tr.status}, not running")
        with self.transaction() as c:
            c.execute("UPDATE trials SET status = 'incomplete', ended_at = ?, end_reason = ? "
                      "WHERE id = ? AND status = 'running'", (_now(), reason, trial_id))
        if trial_id in self.foreign_running:
            self.foreign_running.remove(trial_id)
        return self.get_trial(trial_id)

    # -- studies ------------------------------------------------------------------------------
    def create_study(self, definition: StudyDefinition) -> StudyRecord:
        with self.transaction() as c:
            if c.execute("SELECT 1 FROM studies WHERE name = ?",
                         (definition.name,)).fetchone():
                raise StudyError("study_exists", f"a study named {definition.name!r} exists")
            c.execute("INSERT INTO studies (name, definition_json, created_at) VALUES (?, ?, ?)",
                      (definition.name, definition.model_dump_json(), _now()))
        return self.get_study(definition.name)

    def get_study(self, name: str) -> StudyRecord:
        row = self.conn.execute("SELECT id, name, definition_json, created_at FROM studies "
                                "WHERE name = ?", (name,)).fetchone()
        if row is None:
            known = ", ".join(s.name for s in self.list_studies()) or "none"
            raise StudyError("unknown_study", f"no study named {name!r} (known: {known})")
        return StudyRecord(row[0], row[1], parse_study(json.loads(row[2])), row[3])

    def get_study_by_id(self, study_id: int) -> StudyRecord:
        row = self.conn.execute("SELECT id, name, definition_json, created_at FROM studies "
                                "WHERE id = ?", (study_id,)).fetchone()
        if row is None:
            raise StudyError("unknown_study", f"no study with id {study_id}")
        return StudyRecord(row[0], row[1], parse_study(json.loads(row[2])), row[3])

    def list_studies(self) -> list[StudyRecord]:
        rows = self.conn.execute("SELECT id, name, definition_json, created_at FROM studies "
                                 "ORDER BY id").fetchall()
        return [StudyRecord(r[0], r[1], parse_study(json.loads(r[2])), r[3]) for r in rows]

    # -- participants -------------------------------------------------------------------------
    def register_participant(self, study: str, code: str) -> ParticipantRecord:
        """Add a participant (the next counterbalancing index) and plan their trials."""
        check_participant_code(code)
        st = self.get_study(study)
        d = st.definition
        with self.transaction() as c:
            if c.execute("SELECT 1 FROM participants WHERE study_id = ? AND code = ?",
                         (st.id, code)).fetchone():
                raise StudyError("participant_exists",
                                 f"participant {code!r} is already registered in {study!r}")
            idx = int(c.execute("SELECT COUNT(*) FROM participants WHERE study_id = ?",
                                (st.id,)).fetchone()[0])
            cur = c.execute("INSERT INTO participants (study_id, code, idx, created_at) "
                            "VALUES (?, ?, ?, ?)", (st.id, code, idx, _now()))
            pid = int(cur.lastrowid or 0)
            plan: list[tuple[str, str, str]] = []
            if d.training is not None:
                plan.append(("training", "training", d.training.arena))
            if d.baseline is not None and d.baseline.position == "first":
                plan.append(("baseline", "baseline", d.arena))
            for name in d.order_for(idx):
                plan.append(("condition", name, d.arena_for(d.condition(name))))
            if d.baseline is not None and d.baseline.position == "last":
                plan.append(("baseline", "baseline", d.arena))
            c.executemany(
                "INSERT INTO trials (study_id, participant_id, kind, condition, order_index, "
                "arena) VALUES (?, ?, ?, ?, ?, ?)",
                [(st.id, pid, k, cond, i, arena) for i, (k, cond, arena) in enumerate(plan)])
        return self.get_participant(study, code)

    def get_participant(self, study: str, code: str) -> ParticipantRecord:
        st = self.get_study(study)
        row = self.conn.execute("SELECT id, study_id, code, idx, created_at FROM participants "
                                "WHERE study_id = ? AND code = ?", (st.id, code)).fetchone()
        if row is None:
            raise StudyError("unknown_participant",
                             f"no participant {code!r} in study {study!r}")
        return ParticipantRecord(*row)

    def list_participants(self, study: str) -> list[ParticipantRecord]:
        st = self.get_study(study)
        rows = self.conn.execute("SELECT id, study_id, code, idx, created_at FROM participants "
                                 "WHERE study_id = ? ORDER BY idx", (st.id,)).fetchall()
        return [ParticipantRecord(*r) for r in rows]

    # -- trials -------------------------------------------------------------------------------
    def get_trial(self, trial_id: int) -> TrialRecord:
        row = self.conn.execute(_TRIAL_SELECT + " WHERE t.id = ?", (trial_id,)).fetchone()
        if row is None:
            raise StudyError("unknown_trial", f"no trial with id {trial_id}")
        return _trial_from_row(row)

    def list_trials(self, study: str, participant: str | None = None) -> list[TrialRecord]:
        st = self.get_study(study)
        if participant is None:
            rows = self.conn.execute(
                _TRIAL_SELECT + " WHERE t.study_id = ? ORDER BY p.idx, t.order_index, t.attempt",
                (st.id,)).fetchall()
        else:
            p = self.get_participant(study, participant)
            rows = self.conn.execute(
                _TRIAL_SELECT + " WHERE t.participant_id = ? ORDER BY t.order_index, t.attempt",
                (p.id,)).fetchall()
        return [_trial_from_row(r) for r in rows]

    @staticmethod
    def _slot_done(attempts: list[TrialRecord]) -> bool:
        return any(a.status == "completed" and (a.kind != "training" or a.passed) for a in attempts)

    def next_trial(self, study: str, participant: str) -> TrialRecord | None:
        """The participant's next planned trial in the assigned order (None when done)."""
        trials = self.list_trials(study, participant)
        for slot in sorted({t.order_index for t in trials}):
            attempts = [t for t in trials if t.order_index == slot]
            if self._slot_done(attempts):
                continue
            planned = [t for t in attempts if t.status == "planned"]
            return planned[0] if planned else None
        return None

    def start_trial(self, trial_id: int, *, seed: int, config: dict[str, Any] | None = None,
                    simulated: bool = False, placements: dict[str, Any] | None = None,
                    force: bool = False) -> TrialRecord:
        """Mark a planned trial running. Refused (nothing written) when the trial is not
        planned, when an earlier trial of the order is not done (unless ``force``), or when the
        participant already has a running trial."""
        tr = self.get_trial(trial_id)
        with self.transaction() as c:
            status = c.execute("SELECT status FROM trials WHERE id = ?",
                               (trial_id,)).fetchone()[0]
            if status != "planned":
                raise StudyError("bad_status", f"trial {trial_id} is {status}, not planned")
            running = c.execute("SELECT id, condition FROM trials WHERE participant_id = ? AND "
                                "status = 'running'", (tr.participant_id,)).fetchone()
            if running is not None:
                hint = (" (owned by another host; if that process is gone: ocu-sim study "
                        f"recover {running[0]})" if int(running[0]) in self.foreign_running
                        else "")
                raise StudyError("trial_running",
                                 f"participant {tr.participant!r} already has trial "
                                 f"{running[0]} ({running[1]}) running{hint}")
            if not force:
                rows = c.execute(_TRIAL_SELECT + " WHERE t.participant_id = ? AND "
                                 "t.order_index < ?", (tr.participant_id, tr.order_index)
                                 ).fetchall()
                earlier = [_trial_from_row(r) for r in rows]
                for slot in sorted({t.order_index for t in earlier}):
                    attempts = [t for t in earlier if t.order_index == slot]
                    if not self._slot_done(attempts):
                        what = attempts[0].condition
                        raise StudyError(
                            "out_of_order",
                            f"trial {trial_id} ({tr.condition}) is #{tr.order_index} of "
                            f"{tr.participant!r}'s order; #{slot} ({what}) is not done yet")
            c.execute("UPDATE trials SET status = 'running', seed = ?, config_json = ?, "
                      "placements_json = ?, simulated = ?, owner = ?, heartbeat_at = ?, "
                      "started_at = ? WHERE id = ?",
                      (int(seed), None if config is None else to_json(config),
                       None if placements is None else to_json(placements), int(simulated),
                       _owner(), time.time(), _now(), trial_id))
        return self.get_trial(trial_id)

    def finish_trial(self, trial_id: int, status: Literal["completed", "aborted"], *,
                     reason: str | None = None, sim_time_s: float | None = None) -> TrialRecord:
        """End a running trial. A completed training trial is checked against the study's pass
        criterion (from the log); a failed one gets a new planned attempt (up to
        ``max_attempts``)."""
        if status not in ("completed", "aborted"):
            raise StudyError("bad_status", f"a trial ends completed or aborted, not {status!r}")
        tr = self.get_trial(trial_id)
        if tr.status != "running":
            raise StudyError("bad_status", f"trial {trial_id} is {tr.status}, not running")
        passed: bool | None = None
        with self.transaction() as c:
            if tr.kind == "training" and status == "completed":
                passed = self._training_passed(c, tr, sim_time_s)
            c.execute("UPDATE trials SET status = ?, end_reason = ?, "
                      "sim_time_s = COALESCE(?, sim_time_s), passed = ?, ended_at = ? "
                      "WHERE id = ? AND status = 'running'",
                      (status, reason, sim_time_s, None if passed is None else int(passed),
                       _now(), trial_id))
            if tr.kind == "training" and not passed:
                st = self._study_by_id(c, tr.study_id)
                assert st.training is not None
                n = c.execute("SELECT COUNT(*) FROM trials WHERE participant_id = ? AND "
                              "order_index = ?", (tr.participant_id, tr.order_index)
                              ).fetchone()[0]
                if n < st.training.max_attempts:
                    self._plan_attempt(c, tr)
        return self.get_trial(trial_id)

    def retry_trial(self, trial_id: int) -> TrialRecord:
        """Plan a new attempt of an aborted or incomplete trial (same slot of the order)."""
        tr = self.get_trial(trial_id)
        if tr.status not in ("aborted", "incomplete"):
            raise StudyError("bad_status", f"only an aborted or incomplete trial can be retried; "
                             f"trial {trial_id} is {tr.status}")
        with self.transaction() as c:
            new_id = self._plan_attempt(c, tr)
        return self.get_trial(new_id)

    @staticmethod
    def _plan_attempt(c: sqlite3.Connection, tr: TrialRecord) -> int:
        if c.execute("SELECT 1 FROM trials WHERE participant_id = ? AND order_index = ? AND "
                     "status = 'planned'", (tr.participant_id, tr.order_index)).fetchone():
            raise StudyError("bad_status", f"slot #{tr.order_index} already has a planned attempt")
        attempt = int(c.execute("SELECT MAX(attempt) FROM trials WHERE participant_id = ? AND "
                                "order_index = ?", (tr.participant_id, tr.order_index)
                                ).fetchone()[0]) + 1
        cur = c.execute("INSERT INTO trials (study_id, participant_id, kind, condition, "
                        "order_index, attempt, arena) VALUES (?, ?, ?, ?, ?, ?, ?)",
                        (tr.study_id, tr.participant_id, tr.kind, tr.condition, tr.order_index,
                         attempt, tr.arena))
        return int(cur.lastrowid or 0)

    @staticmethod
    def _study_by_id(c: sqlite3.Connection, study_id: int) -> StudyDefinition:
        row = c.execute("SELECT definition_json FROM studies WHERE id = ?",
                        (study_id,)).fetchone()
        return parse_study(json.loads(row[0]))

    def _training_passed(self, c: sqlite3.Connection, tr: TrialRecord,
                         sim_time_s: float | None) -> bool:
        d = self._study_by_id(c, tr.study_id)
        assert d.training is not None
        ends = c.execute("SELECT t, data_json FROM events WHERE trial_id = ? AND "
                         "type = 'trial_end' ORDER BY seq", (tr.id,)).fetchall()
        completed = [t for t, data in ends if json.loads(data).get("completed")]
        if not completed:
            return False
        collisions = c.execute("SELECT COUNT(*) FROM events WHERE trial_id = ? AND "
                               "type = 'collision'", (tr.id,)).fetchone()[0]
        return bool(completed[0] <= d.training.time_limit_s + 1e-9
                    and collisions <= d.training.max_collisions)

    # -- the log (recorder) ---------------------------------------------------------------------
    def append_log(self, trial_id: int, samples: Sequence[Sequence[Any]],
                   events: Sequence[tuple[int, float, str, str]],
                   task_items: Sequence[Sequence[Any]] = (),
                   task_answers: Sequence[Sequence[Any]] = (), *,
                   scans: Sequence[Sequence[Any]] = (),
                   plans: Sequence[Sequence[Any]] = ()) -> None:
        """One recorder flush, in one transaction. Rows follow :data:`SAMPLE_COLUMNS`; events are
        (seq, t, type, data_json); task items (prompt_id, kind, item_index, t_prompt, region,
        content_json, truth); task answers (prompt_id, item_index, t, response, answer_json,
        correct); scans :data:`SCAN_COLUMNS`; plans :data:`PLAN_COLUMNS`."""
        with self.transaction() as c:
            row = c.execute("SELECT status FROM trials WHERE id = ?", (trial_id,)).fetchone()
            if row is None or row[0] != "running":
                raise StudyError("bad_status", f"trial {trial_id} is not running "
                                 f"({'unknown' if row is None else row[0]})")
            if samples:
                cols = ", ".join(SAMPLE_COLUMNS)
                marks = ", ".join("?" * (len(SAMPLE_COLUMNS) + 1))
                c.executemany(f"INSERT OR REPLACE INTO samples (trial_id, {cols}) "
                              f"VALUES ({marks})", [(trial_id, *s) for s in samples])
            if events:
                c.executemany("INSERT INTO events (trial_id, seq, t, type, data_json) "
                              "VALUES (?, ?, ?, ?, ?)", [(trial_id, *e) for e in events])
            if task_items:
                c.executemany("INSERT OR IGNORE INTO task_items (trial_id, prompt_id, kind, "
                              "item_index, t_prompt, region, content_json, truth) "
                              "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                              [(trial_id, *r) for r in task_items])
            if task_answers:
                c.executemany("INSERT INTO task_answers (trial_id, prompt_id, item_index, t, "
                              "response, answer_json, correct) VALUES (?, ?, ?, ?, ?, ?, ?)",
                              [(trial_id, *r) for r in task_answers])
            if scans:
                c.executemany(f"INSERT OR REPLACE INTO scans (trial_id, {', '.join(SCAN_COLUMNS)}) "
                              f"VALUES ({', '.join('?' * (len(SCAN_COLUMNS) + 1))})",
                              [(trial_id, *r) for r in scans])
            if plans:
                c.executemany(f"INSERT OR REPLACE INTO plans (trial_id, {', '.join(PLAN_COLUMNS)}) "
                              f"VALUES ({', '.join('?' * (len(PLAN_COLUMNS) + 1))})",
                              [(trial_id, *r) for r in plans])
            last_t = samples[-1][1] if samples else None
            c.execute("UPDATE trials SET heartbeat_at = ?, sim_time_s = COALESCE(?, sim_time_s) "
                      "WHERE id = ?", (time.time(), last_t, trial_id))

    # -- questionnaires ------------------------------------------------------------------------
    def save_tlx(self, trial_id: int, answer: object) -> TlxScore:
        """Validate and store the NASA-TLX of a finished trial (one per trial)."""
        tr = self.get_trial(trial_id)
        try:
            parsed = parse_tlx(answer)
        except TlxError as exc:
            raise StudyError("bad_tlx", str(exc)) from exc
        if tr.status not in ("completed", "aborted", "incomplete"):
            raise StudyError("bad_status", f"trial {trial_id} is {tr.status}; the TLX follows "
                             "the trial")
        score = parsed.score()
        with self.transaction() as c:
            if c.execute("SELECT 1 FROM questionnaires WHERE trial_id = ? AND kind = 'tlx'",
                         (trial_id,)).fetchone():
                raise StudyError("bad_tlx", f"trial {trial_id} already has a TLX")
            c.execute("INSERT INTO questionnaires (trial_id, kind, answers_json, raw, weighted, "
                      "created_at) VALUES (?, 'tlx', ?, ?, ?, ?)",
                      (trial_id, parsed.model_dump_json(), score.raw, score.weighted, _now()))
        return score

    # -- reading the log ----------------------------------------------------------------------
    def load_log(self, trial_id: int) -> TrialLog:
        tr = self.get_trial(trial_id)
        c = self.conn
        events = [{"seq": s, "t": t, "type": ty, **json.loads(d)} for s, t, ty, d in c.execute(
            "SELECT seq, t, type, data_json FROM events WHERE trial_id = ? ORDER BY seq",
            (trial_id,))]
        rows = c.execute(f"SELECT {', '.join(SAMPLE_COLUMNS)} FROM samples WHERE trial_id = ? "
                         "ORDER BY tick", (trial_id,)).fetchall()
        samples: dict[str, np.ndarray[Any, Any]] = {}
        for i, name in enumerate(SAMPLE_COLUMNS):
            col = [r[i] for r in rows]
            if name in ("loa", "region"):
                samples[name] = np.array(col, dtype=object)
            elif name in ("tick", "noise", "in_contact", "collisions"):
                samples[name] = np.array(col, dtype=np.int64)
            else:
                samples[name] = np.array([np.nan if v is None else v for v in col],
                                         dtype=np.float64)
        items = [{"prompt_id": r[0], "kind": r[1], "item_index": r[2], "t_prompt": r[3],
                  "region": r[4], "content": json.loads(r[5]), "truth": r[6]}
                 for r in c.execute("SELECT prompt_id, kind, item_index, t_prompt, region, "
                                    "content_json, truth FROM task_items WHERE trial_id = ? "
                                    "ORDER BY t_prompt, item_index", (trial_id,))]
        answers = [{"prompt_id": r[0], "item_index": r[1], "t": r[2], "response": r[3],
                    "answer": json.loads(r[4]), "correct": None if r[5] is None else bool(r[5])}
                   for r in c.execute("SELECT prompt_id, item_index, t, response, answer_json, "
                                      "correct FROM task_answers WHERE trial_id = ? ORDER BY id",
                                      (trial_id,))]
        qs = {k: {"answers": json.loads(a), "raw": raw, "weighted": w}
              for k, a, raw, w in c.execute("SELECT kind, answers_json, raw, weighted FROM "
                                            "questionnaires WHERE trial_id = ?", (trial_id,))}
        return TrialLog(tr, events, samples, items, answers, qs)

    def load_scans(self, trial_id: int) -> list[ScanRecord]:
        """The recorded scans of a trial in time order (ranges in m, +inf = no return)."""
        self.get_trial(trial_id)
        return [ScanRecord(tick=int(r[0]), t=float(r[1]), laser_x=float(r[2]),
                           laser_y=float(r[3]), laser_theta=float(r[4]), angle_min=float(r[5]),
                           angle_increment=float(r[6]), range_min=float(r[7]),
                           range_max=float(r[8]), ranges=decode_ranges(r[9]))
                for r in self.conn.execute(
                    f"SELECT {', '.join(SCAN_COLUMNS)} FROM scans WHERE trial_id = ? "
                    "ORDER BY tick", (trial_id,))]

    def load_plans(self, trial_id: int) -> list[tuple[int, float, int, np.ndarray[Any, Any]]]:
        """The recorded global plans of a trial: (tick, t (s), version, (N, 2) points (m));
        an empty array = no plan from then on."""
        self.get_trial(trial_id)
        return [(int(r[0]), float(r[1]), int(r[2]), decode_plan(r[3]))
                for r in self.conn.execute(
                    f"SELECT {', '.join(PLAN_COLUMNS)} FROM plans WHERE trial_id = ? "
                    "ORDER BY tick", (trial_id,))]

    def blob_bytes(self, trial_id: int) -> dict[str, int]:
        """Bytes of scan and plan blobs stored for one trial."""
        out = {}
        for table, col in (("scans", "ranges_cm"), ("plans", "points_f32")):
            out[table] = int(self.conn.execute(
                f"SELECT COALESCE(SUM(LENGTH({col})), 0) FROM {table} WHERE trial_id = ?",
                (trial_id,)).fetchone()[0])
        return out

    def counts(self, trial_id: int) -> dict[str, int]:
        """Row counts per table for one trial."""
        out = {}
        for table in ("events", "samples", "task_items", "task_answers", "questionnaires",
                      "scans", "plans"):
            out[table] = int(self.conn.execute(f"SELECT COUNT(*) FROM {table} WHERE trial_id = ?",
                                               (trial_id,)).fetchone()[0])
        return out
