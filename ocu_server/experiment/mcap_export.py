"""Per-trial MCAP export that Foxglove opens and replays (optional extra: the ``mcap`` package).

Every channel is JSON (message encoding ``json``, schema encoding ``jsonschema``); the Foxglove
channels carry the official Foxglove JSON schemas unchanged (``foxglove_schemas/``, MIT, from
github.com/foxglove/schemas). Log and publish times are SIMULATED time: nanoseconds since the
trial's start (t = 0), like a ROS bag recorded with ``use_sim_time``; the wall-clock start and
the trial's identity are in the ``ocu-sim.trial`` metadata record.

Frames (ROS REP-105 names): ``map`` -> ``odom`` -> ``base_link`` -> ``laser`` is what the robot
believes (its localisation estimate; odometry is not logged, so ``map -> odom`` is the
identity and ``odom -> base_link`` carries the estimate); ``map -> base_link_truth`` is the
simulator's true pose.

=========================  ==========================  ========================================
topic                      schema                      what
=========================  ==========================  ========================================
``/map``                   ``foxglove.Grid``           the static map (what the planners know),
                                                       once at t = 0 (latched)
``/world``                 ``foxglove.Grid``           the world as simulated (with unmapped
                                                       obstacles), once at t = 0
``/tf_static``             ``foxglove.FrameTransforms``  map -> odom, base_link -> laser, t = 0
``/tf``                    ``foxglove.FrameTransforms``  odom -> base_link (estimate) and
                                                       map -> base_link_truth, every sample
``/scan``                  ``foxglove.LaserScan``      the robot's recorded (noisy, decimated)
                                                       scans in ``laser``; no return = +inf
``/plan``                  ``foxglove.PosesInFrame``   the global plan when it changed (empty:
                                                       no plan)
``/goal``                  ``foxglove.PoseInFrame``    each goal the operator set
``/robot/pose``,           ``foxglove.PoseInFrame``    true pose and estimate in ``map``
``/robot/pose_estimate``
``/ocu/state``             ``ocu.State``               one logged sample (schema: the sample
                                                       columns with their units)
``/ocu/events``            ``ocu.Event``               every logged event (LOA changes with
                                                       initiator and switcher decision, task
                                                       prompts/answers, goals, collisions...)
``/log``                   ``foxglove.Log``            the same events as one-line log messages
=========================  ==========================  ========================================

JSON has no infinity literal, so a no-return beam (+inf, REP-117) is written as the number
``1e999``: valid JSON that every IEEE-754 parser (JavaScript's ``JSON.parse``, Python's
``json``) reads back as +Infinity.
"""

from __future__ import annotations

import base64
import heapq
import json
import math
from collections.abc import Iterator, Sequence
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.scans import ScanRecord
from ocu_server.experiment.store import SAMPLE_COLUMNS, Store, TrialLog

__all__ = ["FOXGLOVE_SCHEMAS", "dumps", "event_message", "event_schema", "event_summary",
           "export_trial_mcap", "foxglove_schema", "frame_transforms", "goal_message",
           "grid_message", "log_message", "plan_message", "scan_message", "sim_ns",
           "state_message", "state_schema", "static_transforms"]

FOXGLOVE_SCHEMAS = ("Grid", "FrameTransforms", "LaserScan", "PosesInFrame", "PoseInFrame", "Log")
"""The official Foxglove schemas used (``foxglove.<name>``; files in ``foxglove_schemas/``)."""

_NUM = {"type": "number"}
_NUM_OR_NULL = {"type": ["number", "null"]}
_INT01 = {"type": "integer", "minimum": 0, "maximum": 1}

_STATE_COLUMNS: dict[str, tuple[dict[str, Any], str]] = {
    "tick": ({"type": "integer", "minimum": 0}, "simulation tick"),
    "t": (_NUM, "simulated time since the trial start (s)"),
    "x": (_NUM, "true x (m, map frame)"),
    "y": (_NUM, "true y (m, map frame)"),
    "theta": (_NUM, "true heading (rad, map frame)"),
    "est_x": (_NUM, "localisation estimate x (m, map frame)"),
    "est_y": (_NUM, "localisation estimate y (m, map frame)"),
    "est_theta": (_NUM, "localisation estimate heading (rad, map frame)"),
    "cmd_v": (_NUM, "commanded linear velocity (m/s, the LOA multiplexer's output)"),
    "cmd_w": (_NUM, "commanded angular velocity (rad/s)"),
    "expert_v": (_NUM_OR_NULL, "the expert planner's linear velocity (m/s); null: no goal"),
    "expert_w": (_NUM_OR_NULL, "the expert planner's angular velocity (rad/s); null: no goal"),
    "loa": ({"type": "string", "enum": ["stop", "teleoperation", "autonomy"]},
            "level of autonomy"),
    "error": (_NUM_OR_NULL, "goal-directed motion error, expert minus commanded speed (m/s)"),
    "error_ema": (_NUM_OR_NULL, "EMA-filtered motion error the switcher uses (m/s)"),
    "noise": (_INT01, "1 while the laser is degraded"),
    "region": ({"type": "string"}, "names of the arena regions the robot is in, comma-separated"),
    "comms_delay_ms": (_NUM_OR_NULL, "weak-comms latency where the robot is (ms); null: none"),
    "in_contact": (_INT01, "1 while the robot touches an obstacle"),
    "collisions": ({"type": "integer", "minimum": 0}, "collisions so far"),
}

_TIME = {"type": "object", "title": "time", "description": "simulated time since the start",
         "properties": {"sec": {"type": "integer", "minimum": 0},
                        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}},
         "required": ["sec", "nsec"]}


def state_schema(columns: Sequence[str] = SAMPLE_COLUMNS) -> dict[str, Any]:
    """JSON Schema of an ``/ocu/state`` message: ``timestamp`` plus one property per sample
    column, typed, with its unit (a column unknown here is typed number/string/null)."""
    props: dict[str, Any] = {"timestamp": _TIME}
    for c in columns:
        typ, desc = _STATE_COLUMNS.get(c, ({"type": ["number", "string", "null"]}, c))
        props[c] = {**typ, "description": desc}
    return {"title": "ocu.State", "description": "one logged sample of an ocu-sim trial",
            "type": "object", "properties": props, "required": list(props),
            "additionalProperties": False}


def _then(*required: str, **props: Any) -> dict[str, Any]:
    return {"properties": {"data": {"type": "object", "required": list(required),
                                    "properties": props}}}


def event_schema() -> dict[str, Any]:
    """JSON Schema of an ``/ocu/events`` message: ``{timestamp, seq, t, type, summary, data}``,
    with the fields of LOA changes, goals and task prompts/answers required by type."""
    loa = {"type": "string", "enum": ["stop", "teleoperation", "autonomy"]}
    cases = {
        "loa_changed": _then("initiator", "previous", "new", initiator={"type": "string"},
                             previous=loa, new=loa, reason={"type": ["string", "null"]},
                             error_ema={"type": "number"}, speed={"type": "number"},
                             decision={"type": "object"}),
        "loa_refused": _then("requested", "initiator", "reason"),
        "goal_status": _then("status", status={"type": "string"},
                             goal={"type": ["object", "null"]}),
        "task_prompt": _then("id", "kind", id={"type": "string"}, kind={"type": "string"}),
        "task_answer": _then("id", id={"type": "string"}),
        "collision": _then("count", count={"type": "integer"}),
    }
    return {
        "title": "ocu.Event", "description": "one logged event of an ocu-sim trial",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "seq": {"type": "integer", "minimum": 0, "description": "order in the trial log"},
            "t": {"type": "number", "description": "simulated time (s)"},
            "type": {"type": "string", "description": "event type (loa_changed, goal_status, "
                     "task_prompt, task_answer, collision, noise, region, comms, mark, ...)"},
            "summary": {"type": "string", "description": "one line for people"},
            "data": {"type": "object", "description": "the event's fields"}},
        "required": ["timestamp", "seq", "t", "type", "summary", "data"],
        "additionalProperties": False,
        "allOf": [{"if": {"properties": {"type": {"const": k}}}, "then": v}
                  for k, v in cases.items()]}


@cache
def foxglove_schema(name: str) -> bytes:
    return (resources.files("ocu_server.experiment") / "foxglove_schemas"
            / f"{name}.json").read_bytes()


# -- messages ---------------------------------------------------------------------------------
def sim_ns(t: float) -> int:
    return max(0, round(t * 1e9))


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quat(theta: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2), "w": math.cos(theta / 2)}


def pose_dict(x: float, y: float, theta: float) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quat(theta)}


def transform(ns: int, parent: str, child: str, x: float, y: float, theta: float) -> dict[str, Any]:
    return {"timestamp": stamp(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": 0.0}, "rotation": _quat(theta)}


def dumps(msg: dict[str, Any]) -> bytes:
    return json.dumps(msg, separators=(",", ":"), allow_nan=False).encode()


def grid_message(occ: Any) -> dict[str, Any]:
    """An occupancy grid (-1/0..100) as a foxglove.Grid with an ``occupancy`` int8 field and
    RGBA colour fields (occupied black, free near-white, unknown translucent grey)."""
    d = np.asarray(occ.data, dtype=np.int8)
    cells = np.empty((*d.shape, 5), dtype=np.uint8)
    cells[..., 0] = d.view(np.uint8)
    shade = np.clip(245.0 - 2.45 * d.astype(np.float64), 0, 245).astype(np.uint8)
    cells[..., 1] = cells[..., 2] = cells[..., 3] = shade
    cells[..., 4] = 255
    unknown = d < 0
    cells[unknown, 1:4] = 128
    cells[unknown, 4] = 96
    fields = [{"name": "occupancy", "offset": 0, "type": 2}]  # INT8
    fields += [{"name": n, "offset": i + 1, "type": 1}  # UINT8
               for i, n in enumerate(("red", "green", "blue", "alpha"))]
    return {"timestamp": stamp(0), "frame_id": "map",
            "pose": pose_dict(float(occ.origin_x), float(occ.origin_y), 0.0),
            "column_count": int(d.shape[1]),
            "cell_size": {"x": float(occ.resolution), "y": float(occ.resolution)},
            "row_stride": int(d.shape[1]) * 5, "cell_stride": 5, "fields": fields,
            "data": base64.b64encode(cells.tobytes()).decode("ascii")}


def scan_message(sc: ScanRecord) -> bytes:
    ns = sim_ns(sc.t)
    n = len(sc.ranges)
    ranges = [1e999 if not math.isfinite(r) else round(float(r), 3) for r in sc.ranges]
    msg = {"timestamp": stamp(ns), "frame_id": "laser", "pose": pose_dict(0.0, 0.0, 0.0),
           "start_angle": sc.angle_min,
           "end_angle": sc.angle_min + max(n - 1, 0) * sc.angle_increment,
           "ranges": ranges, "intensities": []}
    # json writes inf as the non-JSON word Infinity; 1e999 is a JSON number that parses as +inf
    return json.dumps(msg, separators=(",", ":")).replace("Infinity", "1e999").encode()


def plan_message(ns: int, pts: npt.NDArray[np.float64]) -> dict[str, Any]:
    poses = []
    for i in range(len(pts)):
        j = min(i + 1, len(pts) - 1)
        k = j - 1 if j == i else i
        heading = math.atan2(pts[j, 1] - pts[k, 1], pts[j, 0] - pts[k, 0]) if j != k else 0.0
        poses.append(pose_dict(float(pts[i, 0]), float(pts[i, 1]), heading))
    return {"timestamp": stamp(ns), "frame_id": "map", "poses": poses}


def event_summary(ev: dict[str, Any]) -> str:
    ty = ev["type"]
    if ty == "loa_changed":
        why = f": {ev['reason']}" if ev.get("reason") else ""
        return f"LOA {ev.get('previous')} -> {ev.get('new')} by {ev.get('initiator')}{why}"
    if ty == "loa_refused":
        return f"LOA {ev.get('requested')} refused ({ev.get('initiator')}): {ev.get('reason')}"
    if ty == "goal_status":
        g = ev.get("goal") or {}
        where = f" ({g['x']:.2f}, {g['y']:.2f})" if "x" in g and "y" in g else ""
        why = f": {ev['reason']}" if ev.get("reason") else ""
        return f"goal {ev.get('status')}{where}{why}"
    if ty == "task_prompt":
        return f"task {ev.get('kind')} {ev.get('id')} prompted"
    if ty == "task_answer":
        return f"task {ev.get('id')} answered: {json.dumps(ev.get('answer'), default=str)}"
    if ty == "mark":
        return f"mark {ev.get('label')}" + (f": {ev['note']}" if ev.get("note") else "")
    rest = {k: v for k, v in ev.items() if k not in ("seq", "t", "type")}
    return f"{ty} {json.dumps(rest, default=str, separators=(',', ':'))}"


def event_message(ev: dict[str, Any]) -> dict[str, Any]:
    """An ``/ocu/events`` message (:func:`event_schema`) from a logged event
    ``{"seq", "t", "type", **data}``."""
    ns = sim_ns(float(ev["t"]))
    return {"timestamp": stamp(ns), "seq": int(ev["seq"]), "t": float(ev["t"]),
            "type": str(ev["type"]), "summary": event_summary(ev),
            "data": json_clean({k: v for k, v in ev.items() if k not in ("seq", "t", "type")})}


def log_message(ev: dict[str, Any]) -> dict[str, Any]:
    """A ``foxglove.Log`` line for a logged event (WARNING for collisions, refusals...)."""
    level = 3 if ev["type"] in _WARN_EVENTS else 2  # WARNING / INFO
    return {"timestamp": stamp(sim_ns(float(ev["t"]))), "level": level,
            "message": event_summary(ev), "name": f"ocu-sim/{ev['type']}", "file": "",
            "line": 0}


def goal_message(ev: dict[str, Any]) -> dict[str, Any] | None:
    """A ``/goal`` ``foxglove.PoseInFrame`` for an event that set a goal, else None."""
    g = ev.get("goal")
    if ev["type"] != "goal_status" or ev.get("status") != "active" or not isinstance(g, dict):
        return None
    return {"timestamp": stamp(sim_ns(float(ev["t"]))), "frame_id": "map",
            "pose": pose_dict(float(g["x"]), float(g["y"]), float(g.get("theta") or 0.0))}


def state_message(ns: int, row: dict[str, Any]) -> dict[str, Any]:
    """An ``/ocu/state`` message (:func:`state_schema`) from one sample row (column -> value)."""
    out: dict[str, Any] = {"timestamp": stamp(ns)}
    for c, v in row.items():
        out[c] = v.item() if hasattr(v, "item") else v
    return dict(json_clean(out))


def static_transforms(laser: dict[str, Any]) -> dict[str, Any]:
    """``/tf_static``: map -> odom (identity) and base_link -> laser (the mount, m)."""
    return {"transforms": [
        transform(0, "map", "odom", 0.0, 0.0, 0.0),
        transform(0, "base_link", "laser", float(laser.get("mount_x", -0.15)),
                  float(laser.get("mount_y", 0.0)), 0.0)]}


def frame_transforms(ns: int, pose: tuple[float, float, float],
                     estimate: tuple[float, float, float]) -> dict[str, Any]:
    """``/tf``: odom -> base_link (the estimate) and map -> base_link_truth (the truth)."""
    return {"transforms": [transform(ns, "odom", "base_link", *estimate),
                           transform(ns, "map", "base_link_truth", *pose)]}


_Msg = tuple[int, int, bytes]
"""(log time ns, channel id, JSON data)"""
_WARN_EVENTS = {"collision", "loa_refused", "deadman", "input_clamped", "input_rejected",
                "task_answer_refused"}


def json_clean(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): json_clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [json_clean(x) for x in v]
    return v


# -- the export -------------------------------------------------------------------------------
def export_trial_mcap(store: Store, trial_id: int, path: str | Path, *,
                      scans: bool = True, world: bool = True) -> Path:
    """Write one trial's log as an MCAP file Foxglove replays (see the module docstring);
    ``scans`` / ``world``: include ``/scan`` and ``/world``. The file appears complete or not
    at all (written under ``.part``, then renamed). Raises StudyError without ``mcap``."""
    try:
        from mcap.writer import CompressionType, Writer
    except ImportError as exc:
        raise StudyError("export_format", "MCAP export needs the mcap package "
                         "(pip install 'ocu-sim[mcap]')") from exc
    try:
        import zstandard  # noqa: F401
        compression = CompressionType.ZSTD
    except ImportError:
        compression = CompressionType.NONE
    from ocu_server.experiment.replay import TrialPlayback

    pb = TrialPlayback(store, trial_id)
    log = pb.log
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".part")
    try:
        with tmp.open("wb") as fh:
            w = Writer(fh, compression=compression)
            w.start(profile="", library="ocu-sim")
            _write(w, pb, log, scans=scans, world=world)
            w.finish()  # type: ignore[no-untyped-call]
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    tmp.replace(out)
    return out


def _write(w: Any, pb: Any, log: TrialLog, *, scans: bool, world: bool) -> None:
    tr = log.trial
    cfg = tr.config or {}
    laser = cfg.get("laser") or {}
    meta = {"participant": tr.participant, "condition": tr.condition, "kind": tr.kind,
            "trial_id": str(tr.id), "attempt": str(tr.attempt), "seed": str(tr.seed),
            "arena": tr.arena, "status": tr.status, "simulated": str(tr.simulated).lower(),
            "started_at": tr.started_at or "", "ended_at": tr.ended_at or "",
            "end_reason": tr.end_reason or "", "time": "simulated, ns since the trial start"}
    w.add_metadata("ocu-sim.trial", meta)
    fox = {n: w.register_schema(f"foxglove.{n}", "jsonschema", foxglove_schema(n))
           for n in FOXGLOVE_SCHEMAS}
    own_state = w.register_schema("ocu.State", "jsonschema",
                                  json.dumps(state_schema(tuple(log.samples))).encode())
    own_event = w.register_schema("ocu.Event", "jsonschema", json.dumps(event_schema()).encode())
    channel_meta = {"trial_id": str(tr.id), "participant": tr.participant,
                    "condition": tr.condition}

    def channel(topic: str, schema_id: int) -> int:
        return int(w.register_channel(topic, "json", schema_id, channel_meta))

    # -- the maps, once (latched) ----------------------------------------------------------
    first: list[_Msg] = []
    grids: list[tuple[str, Any]] = []
    try:
        from ocu_server.arena import ArenaError, load_arena

        arena = load_arena(tr.arena)
        grids.append(("/map", arena.static_map))
        if world:
            grids.append(("/world", arena.world))
    except (ArenaError, OSError) as exc:
        w.add_metadata("ocu-sim.warnings", {"map": f"arena {tr.arena!r} not loaded: {exc}"})
    for topic, occ in grids:
        first.append((0, channel(topic, fox["Grid"]), dumps(grid_message(occ))))
    first.append((0, channel("/tf_static", fox["FrameTransforms"]),
                  dumps(static_transforms(laser))))

    # -- per sample: frames, poses, state -----------------------------------------------------
    ch_tf = channel("/tf", fox["FrameTransforms"])
    ch_pose = channel("/robot/pose", fox["PoseInFrame"])
    ch_est = channel("/robot/pose_estimate", fox["PoseInFrame"])
    ch_state = channel("/ocu/state", own_state)
    ch_scan = channel("/scan", fox["LaserScan"]) if scans and pb.scans else None
    ch_plan = channel("/plan", fox["PosesInFrame"]) if pb.plans else None
    ch_goal = channel("/goal", fox["PoseInFrame"])
    ch_ev = channel("/ocu/events", own_event)
    ch_log = channel("/log", fox["Log"])

    def samples() -> Iterator[_Msg]:
        s = log.samples
        cols = list(s)
        for f in pb.frames():
            ns = sim_ns(f.t)
            (x, y, th), (ex, ey, eth) = f.pose, f.estimate
            yield ns, ch_tf, dumps(frame_transforms(ns, f.pose, f.estimate))
            yield ns, ch_pose, dumps({"timestamp": stamp(ns), "frame_id": "map",
                                       "pose": pose_dict(x, y, th)})
            yield ns, ch_est, dumps({"timestamp": stamp(ns), "frame_id": "map",
                                      "pose": pose_dict(ex, ey, eth)})
            yield ns, ch_state, dumps(state_message(ns, {c: s[c][f.index] for c in cols}))

    def recorded() -> Iterator[_Msg]:
        if ch_scan is not None:
            for sc in pb.scans:
                yield sim_ns(sc.t), ch_scan, scan_message(sc)

    def plans() -> Iterator[_Msg]:
        if ch_plan is not None:
            for _tick, t, _version, pts in pb.plans:
                yield sim_ns(t), ch_plan, dumps(plan_message(sim_ns(t), pts))

    def events() -> Iterator[_Msg]:
        for ev in sorted(log.events, key=lambda e: (float(e["t"]), int(e["seq"]))):
            ns = sim_ns(float(ev["t"]))
            yield ns, ch_ev, dumps(event_message(ev))
            yield ns, ch_log, dumps(log_message(ev))
            goal = goal_message(ev)
            if goal is not None:
                yield ns, ch_goal, dumps(goal)

    # Written in log-time order (Foxglove then reads chunks without overlap).
    seq: dict[int, int] = {}
    for ns, ch, data in heapq.merge(first, samples(), recorded(), plans(), events(),
                                    key=lambda m: m[0]):
        seq[ch] = seq.get(ch, -1) + 1
        w.add_message(ch, ns, data, ns, seq[ch])
