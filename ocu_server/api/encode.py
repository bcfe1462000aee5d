"""Turning Trial objects (states, events, arenas) into protocol v1 messages.

Outgoing numbers are rounded (poses to 0.1 mm / 1e-4 rad, ranges to cm) to keep frames small.
"""

from __future__ import annotations

import base64
import dataclasses
import enum
import math
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt
import pydantic_core

from ocu_server import polyline
from ocu_server.api.protocol import (
    AlertMessage,
    ArenaMsg,
    CollisionMessage,
    EventMessage,
    GoalStatusMessage,
    LoaChangedMessage,
    MapMsg,
    PathMsg,
    PoseMsg,
    ScanMsg,
    StateMessage,
    TaskPromptMessage,
    TwistMsg,
    finite,
)
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.trial.types import Event, ScanSnapshot, TrialState

LOA_SPEECH = {"teleoperation": "teleoperation", "autonomy": "autonomy", "stop": "stopped",
              "shared": "shared control"}
#: Alert sound per new LOA (shared control has its own, so it is told apart by ear).
LOA_SOUND = {"shared": "chime"}
SPEECH_DELAY_S = 1.2  # EMICS.md: alarm first, speech about 1.2 s later
PATH_TOLERANCE_M = 0.01  # path simplification tolerance (m)


class _HasModelDump(Protocol):
    def model_dump(self, *, mode: str = ...) -> dict[str, Any]: ...


def jsonable(x: Any, _depth: int = 0) -> Any:
    """A JSON-safe copy of ``x`` (numpy, dataclasses, pydantic, enums, tuples; NaN -> None)."""
    if _depth > 16:
        return None
    if x is None or isinstance(x, bool | int | str):
        return x
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, np.generic):
        return jsonable(x.item(), _depth + 1)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist(), _depth + 1)
    if isinstance(x, enum.Enum):
        return jsonable(x.value, _depth + 1)
    if isinstance(x, dict):
        return {str(k): jsonable(v, _depth + 1) for k, v in x.items()}
    if isinstance(x, list | tuple | set | frozenset):
        return [jsonable(v, _depth + 1) for v in x]
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: jsonable(getattr(x, f.name), _depth + 1) for f in dataclasses.fields(x)}
    if hasattr(x, "model_dump"):
        dumped: Any = x.model_dump(mode="json")
        return jsonable(dumped, _depth + 1)
    return str(x)


# Outgoing messages are built from our own typed values with ``model_construct`` (no validation):
# building ~10 validated models per tick per session was a measurable share of the loop's time.
def pose_msg(p: Pose2D) -> PoseMsg:
    return PoseMsg.model_construct(x=round(finite(float(p.x)), 4), y=round(finite(float(p.y)), 4),
                                   theta=round(finite(float(p.theta)), 4))


def twist_msg(c: Twist2D) -> TwistMsg:
    return TwistMsg.model_construct(v=round(finite(float(c.v)), 4), w=round(finite(float(c.w)), 4))


def _text(x: Any) -> str:
    """Enum values as their value (``Loa.AUTONOMY`` -> ``"autonomy"``)."""
    return str(getattr(x, "value", x))


def scan_msg(scan: ScanSnapshot, beams: int) -> ScanMsg:
    """Decimate to at most ``beams`` evenly spaced beams (keeping the first) and quantise to cm."""
    ranges = np.asarray(scan.ranges, dtype=np.float64)
    n = int(ranges.size)
    stride = max(1, math.ceil((n - 1) / (beams - 1))) if n > 1 else 1
    r = ranges[::stride]
    r = np.where(np.isfinite(r), np.minimum(r, scan.range_max), scan.range_max)
    cm: list[int] = np.rint(r * 100.0).astype(np.int32).tolist()
    return ScanMsg.model_construct(
        t=round(float(scan.t), 4), angle_min=round(float(scan.angle_min), 6),
        angle_increment=round(float(scan.angle_increment) * stride, 8),
        range_max=float(scan.range_max), ranges=cm, pose=pose_msg(scan.laser_pose))


def path_msg(path: npt.NDArray[np.float64] | None, version: int) -> PathMsg:
    """The plan simplified (Douglas-Peucker, 1 cm: :mod:`ocu_server.polyline`, exactly
    scikit-image's ``approximate_polygon``) and rounded to mm."""
    if path is None or len(path) == 0:
        return PathMsg(version=version, points=[])
    pts = np.asarray(path, dtype=np.float64)[:, :2]
    if len(pts) > 2:
        pts = polyline.simplify(pts, PATH_TOLERANCE_M)
    rounded: list[tuple[float, float]] = [(float(x), float(y)) for x, y in np.round(pts, 3)]
    return PathMsg(version=version, points=rounded)


def switcher_json(raw: dict[str, Any] | None) -> dict[str, Any] | None:
    """The switcher decision as JSON-safe data (None when there is none)."""
    out = jsonable(raw) if raw is not None else None
    return out if isinstance(out, dict) else None


def state_message(s: TrialState, scan: ScanMsg | None, path: PathMsg | None,
                  ack: int | None, switcher: dict[str, Any] | bool | None = True
                  ) -> StateMessage:
    """The ``state`` frame of one tick (``scan`` / ``path`` only when new).

    ``switcher``: the already converted decision (a cache), or True to convert ``s.switcher``.
    """
    sw = switcher_json(s.switcher) if switcher is True else switcher
    comms = ({k: float(v) for k, v in s.comms.items()} if s.comms is not None else None)
    return StateMessage.model_construct(
        type="state", seq=int(s.tick), t=round(float(s.t), 4), pose=pose_msg(s.pose),
        pose_estimate=pose_msg(s.pose_estimate), velocity=twist_msg(s.velocity),
        cmd=twist_msg(s.cmd),
        expert_cmd=twist_msg(s.expert_cmd) if s.expert_cmd is not None else None,
        loa=_text(s.loa), mode=_text(s.mode),
        goal=pose_msg(s.goal) if s.goal is not None else None,
        goal_status=_text(s.goal_status), scan=scan, path=path,
        error=round(finite(float(s.error)), 5), error_ema=round(finite(float(s.error_ema)), 5),
        switcher=sw if isinstance(sw, dict) else None,
        collisions=int(s.collisions), in_contact=bool(s.in_contact),
        active_regions=list(s.active_regions), noise_active=bool(s.noise_active), comms=comms,
        route_index=int(s.route_index), completed=bool(s.completed), ack=ack,
        operator_state=switcher_json(s.operator_state), intent=switcher_json(s.intent),
        negotiation=switcher_json(s.negotiation),
    )


def _pose_fields(p: Pose2D) -> dict[str, float]:
    return {"x": round(finite(float(p.x)), 4), "y": round(finite(float(p.y)), 4),
            "theta": round(finite(float(p.theta)), 4)}


def _twist_fields(c: Twist2D) -> dict[str, float]:
    return {"v": round(finite(float(c.v)), 4), "w": round(finite(float(c.w)), 4)}


def state_frame(s: TrialState, scan: ScanMsg | None, path: PathMsg | None, ack: int | None,
                switcher: dict[str, Any] | bool | None = True) -> str:
    """The ``state`` frame's JSON text: byte for byte
    ``state_message(s, scan, path, ack, switcher).model_dump_json(exclude=...)`` with ``scan``
    / ``path`` left out when None, built from plain values by pydantic-core's serializer
    without the ~14 sub-models (``model_construct`` ~3 us each; ~84 -> ~36 us a frame).
    ``tests/test_server_encode.py`` checks the equality on real trials."""
    sw = switcher_json(s.switcher) if switcher is True else switcher
    d: dict[str, Any] = {
        "type": "state", "seq": int(s.tick), "t": round(float(s.t), 4),
        "pose": _pose_fields(s.pose), "pose_estimate": _pose_fields(s.pose_estimate),
        "velocity": _twist_fields(s.velocity), "cmd": _twist_fields(s.cmd),
        "expert_cmd": _twist_fields(s.expert_cmd) if s.expert_cmd is not None else None,
        "loa": _text(s.loa), "mode": _text(s.mode),
        "goal": _pose_fields(s.goal) if s.goal is not None else None,
        "goal_status": _text(s.goal_status)}
    if scan is not None:
        d["scan"] = scan.model_dump()
    if path is not None:
        d["path"] = path.model_dump()
    d.update(
        error=round(finite(float(s.error)), 5), error_ema=round(finite(float(s.error_ema)), 5),
        switcher=sw if isinstance(sw, dict) else None,
        collisions=int(s.collisions), in_contact=bool(s.in_contact),
        active_regions=list(s.active_regions), noise_active=bool(s.noise_active),
        comms={k: float(v) for k, v in s.comms.items()} if s.comms is not None else None,
        route_index=int(s.route_index), completed=bool(s.completed), ack=ack,
        operator_state=switcher_json(s.operator_state), intent=switcher_json(s.intent),
        negotiation=switcher_json(s.negotiation))
    return pydantic_core.to_json(d).decode()


def _pose_from(d: Any) -> PoseMsg | None:
    if isinstance(d, Pose2D):
        return pose_msg(d)
    if isinstance(d, dict) and {"x", "y"} <= d.keys():
        try:
            return pose_msg(Pose2D(float(d["x"]), float(d["y"]), float(d.get("theta", 0.0))))
        except (TypeError, ValueError):
            return None
    return None


def event_messages(ev: Event) -> list[StateMessage | LoaChangedMessage | GoalStatusMessage
                                      | CollisionMessage | TaskPromptMessage | AlertMessage
                                      | EventMessage]:
    """Protocol messages for one Trial event (``loa_refused`` is handled by the session)."""
    d = dict(ev.data)
    t = round(ev.t, 4)
    d.pop("t", None)
    if ev.type == "loa_changed":
        initiator = str(jsonable(d.pop("initiator", "system")))
        new = str(jsonable(d.pop("new", d.pop("to", d.pop("loa", "")))))
        prev_raw = jsonable(d.pop("previous", d.pop("from", None)))
        reasons_raw = d.pop("reasons", None)
        reasons = jsonable(reasons_raw)
        if reasons is not None and not isinstance(reasons, dict):
            reasons = {"value": reasons}
        if d:
            reasons = {**(reasons or {}), **jsonable(d)}
        speech = LOA_SPEECH.get(new, new)
        return [
            LoaChangedMessage(t=t, initiator=initiator,
                              previous=str(prev_raw) if prev_raw is not None else None,
                              new=new, reasons=reasons),
            AlertMessage(t=t, kind="loa", text=f"LOA: {speech} (by {initiator})",
                         initiator=initiator, sound=LOA_SOUND.get(new, "alarm"), speech=speech,
                         speech_delay_s=SPEECH_DELAY_S),
        ]
    if ev.type == "goal_status":
        status = str(jsonable(d.pop("status", "")))
        goal = _pose_from(d.pop("goal", None))
        gid = d.pop("goal_id", None)
        rest = jsonable(d)
        return [GoalStatusMessage(t=t, status=status, goal=goal, details=rest or None,
                                  goal_id=int(gid) if isinstance(gid, int) else None)]
    if ev.type == "collision":
        count_raw = d.pop("count", d.pop("collisions", None))
        count = int(count_raw) if isinstance(count_raw, int | float | np.integer) else None
        rest = jsonable(d)
        return [CollisionMessage(t=t, count=count, details=rest or None)]
    if ev.type == "task_prompt":
        prompt = jsonable(d)
        return [TaskPromptMessage(t=t, prompt=prompt if isinstance(prompt, dict) else {})]
    out: list[StateMessage | LoaChangedMessage | GoalStatusMessage | CollisionMessage
              | TaskPromptMessage | AlertMessage | EventMessage] = []
    data = jsonable(d)
    out.append(EventMessage(t=t, name=ev.type, data=data if isinstance(data, dict) else {}))
    if ev.type == "deadman":
        out.append(AlertMessage(t=t, kind="deadman",
                                text="No teleop command for the deadman time: stopped"))
    if ev.type == "watchdog" and d.get("active"):
        out.append(AlertMessage(t=t, kind="watchdog", sound="alarm",
                                text="Server overloaded: robot stopped until the simulation "
                                     "catches up"))
    return out


def _pose_of(obj: Any) -> PoseMsg:
    return pose_msg(Pose2D(float(obj.x), float(obj.y), float(getattr(obj, "theta", 0.0))))


def arena_message(arena: Any) -> ArenaMsg:
    """The hello's arena: static map PNG (base64), waypoints, route, regions.

    Unmapped obstacles, victims and hazards are truth the operator must find: not sent.
    Sessions build it once, in a thread: the compiled path kernel is loaded here too, so the
    first ``path`` frame never compiles on the event loop.
    """
    polyline.warm_up()
    m = arena.static_map
    sc = arena.scenario
    waypoints_raw = getattr(sc, "waypoints", {}) or {}
    regions_raw = jsonable(getattr(sc, "regions", []) or [])
    regions = [r for r in regions_raw if isinstance(r, dict)] if isinstance(regions_raw, list) \
        else []
    return ArenaMsg(
        name=str(arena.name),
        map=MapMsg(png_base64=base64.b64encode(m.to_png()).decode("ascii"),
                   resolution=float(m.resolution),
                   origin=PoseMsg(x=float(m.origin_x), y=float(m.origin_y), theta=0.0),
                   width=int(m.width), height=int(m.height)),
        start=_pose_of(sc.start),
        waypoints={str(k): _pose_of(v) for k, v in dict(waypoints_raw).items()},
        route=[str(r) for r in (getattr(sc, "route", []) or [])],
        regions=regions,
    )
