"""OCU protocol v1: every WebSocket message as a pydantic model with a ``type`` discriminator.

Units: m, m/s, rad, rad/s; ``t`` is simulated time (s); ``server_time`` / ``client_time`` are
wall-clock seconds (the client's own clock for ``client_time``). Poses are in the world (map)
frame. Laser ranges are quantised to integer centimetres. See ``docs/protocol.md``.
"""

from __future__ import annotations

import json
import math
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError

PROTOCOL_VERSION = 1

LoaName = Literal["stop", "teleoperation", "autonomy", "shared"]
Role = Literal["driver", "observer"]

# Finite floats only: JSON has no NaN/Infinity, but Python's parser accepts the tokens and turns
# 1e999 into inf, so every client-supplied float is checked again here.
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
ClientSeq = Annotated[int, Field(ge=0, le=2**53)]


class _Msg(BaseModel):
    model_config = ConfigDict(extra="forbid")


class _Cmd(_Msg):
    """A client command: strict types (no bool or string stands for a number, no float for
    an integer ``seq``)."""

    model_config = ConfigDict(extra="forbid", strict=True)


# --------------------------------------------------------------------------------------------
# shared payloads
class PoseMsg(_Msg):
    """A world-frame pose (m, m, rad)."""

    x: float
    y: float
    theta: float


class TwistMsg(_Msg):
    """A velocity: linear ``v`` (m/s) and angular ``w`` (rad/s)."""

    v: float
    w: float


class ScanMsg(_Msg):
    """A decimated laser scan; beam i is at ``angle_min + i * angle_increment`` (rad, laser frame).

    ``ranges`` are integer centimetres; a value >= ``range_max`` (m, times 100) means no return.
    ``pose`` is the world-frame laser pose at the time of the scan (s, ``t``).
    """

    t: float
    angle_min: float
    angle_increment: float
    range_max: float
    ranges: list[int]
    pose: PoseMsg


class PathMsg(_Msg):
    """The robot's global plan (world frame, m), simplified to 1 cm; ``version`` increments."""

    version: int
    points: list[tuple[float, float]]


class MapMsg(_Msg):
    """The static map as a PNG (base64; image row 0 = top = highest y; ROS colours).

    ``origin`` is the world position (m) of the lower-left corner of the lower-left cell.
    """

    png_base64: str
    resolution: float
    origin: PoseMsg
    width: int
    height: int


class ArenaMsg(_Msg):
    """What the operator is allowed to know about the arena (no unmapped obstacles, no victims)."""

    name: str
    map: MapMsg
    start: PoseMsg
    waypoints: dict[str, PoseMsg]
    route: list[str]
    regions: list[dict[str, Any]]


class LimitsMsg(_Msg):
    """Velocity limits the server clamps ``teleop`` to (m/s, rad/s)."""

    max_v: float
    max_reverse_v: float
    max_w: float


# --------------------------------------------------------------------------------------------
# server -> client
class StateMessage(_Msg):
    """One simulation tick. ``path`` and ``scan`` are present only when new (else omitted).

    ``seq`` is the tick number; ``ack`` the highest client ``seq`` the server has applied to the
    simulation (for command -> state latency), or null.
    """

    type: Literal["state"] = "state"
    seq: int
    t: float
    pose: PoseMsg
    pose_estimate: PoseMsg
    velocity: TwistMsg
    cmd: TwistMsg
    expert_cmd: TwistMsg | None
    loa: str
    mode: str
    goal: PoseMsg | None
    goal_status: str
    scan: ScanMsg | None = None
    path: PathMsg | None = None
    error: float
    error_ema: float
    switcher: dict[str, Any] | None
    collisions: int
    in_contact: bool
    active_regions: list[str]
    noise_active: bool
    comms: dict[str, float] | None
    route_index: int
    completed: bool
    ack: int | None
    # Switcher plugins (docs/switchers.md): cognitive availability, BOIR intent, negotiation.
    operator_state: dict[str, Any] | None = None
    intent: dict[str, Any] | None = None
    negotiation: dict[str, Any] | None = None


class HelloMessage(_Msg):
    """First message on every connection."""

    type: Literal["hello"] = "hello"
    protocol: int = PROTOCOL_VERSION
    server: str
    session: str
    role: Role
    client_id: str
    mode: str
    switcher: str
    sim_rate_hz: float
    arena: ArenaMsg
    limits: LimitsMsg
    loas: list[str]
    state: StateMessage | None  # latest full state (with path and scan), None before tick 0


class RoleMessage(_Msg):
    """This client's role, or who drives, changed. Sent to the client whose role changed and
    to every observer when the driver joins, leaves or changes (``driver`` null: the lease is
    free, send ``take_over``). ``reason``: ``joined`` | ``take_over`` | ``left``."""

    type: Literal["role"] = "role"
    role: Role
    driver: str | None  # client id of the current driver
    reason: str | None = None


class LoaChangedMessage(_Msg):
    """The level of autonomy changed; ``initiator`` is e.g. operator | emics | system."""

    type: Literal["loa_changed"] = "loa_changed"
    t: float
    initiator: str
    previous: str | None
    new: str
    reasons: dict[str, Any] | None = None


class GoalStatusMessage(_Msg):
    """The navigation goal's status changed (idle | active | succeeded | aborted | cancelled)."""

    type: Literal["goal_status"] = "goal_status"
    t: float
    status: str
    goal: PoseMsg | None = None
    details: dict[str, Any] | None = None
    goal_id: int | None = None  # which goal (one per ``goal`` accepted): one outcome per goal


class CollisionMessage(_Msg):
    """A new contact episode started; ``count`` is the total so far."""

    type: Literal["collision"] = "collision"
    t: float
    count: int | None = None
    details: dict[str, Any] | None = None


class TaskPromptMessage(_Msg):
    """A secondary-task prompt for the operator (shape defined by the task)."""

    type: Literal["task_prompt"] = "task_prompt"
    t: float
    prompt: dict[str, Any]


class AlertMessage(_Msg):
    """Something the OCU must announce: ``sound``, then ``speech`` after ``speech_delay_s``."""

    type: Literal["alert"] = "alert"
    t: float
    kind: str  # loa | deadman | comms | ...
    text: str
    initiator: str | None = None
    sound: str | None = None
    speech: str | None = None
    speech_delay_s: float | None = None


class EventMessage(_Msg):
    """Any other trial event (noise, region, deadman, comms, task_answer, trial_end, ...)."""

    type: Literal["event"] = "event"
    t: float
    name: str
    data: dict[str, Any]


class ErrorMessage(_Msg):
    """A rejected or modified request; the connection stays open unless said otherwise.

    ``severity`` is ``warning`` when the request was applied in a modified form (``clamped``).
    ``ref`` echoes the offending message's ``seq`` when it had one.
    """

    type: Literal["error"] = "error"
    code: str
    message: str
    severity: Literal["error", "warning"] = "error"
    ref: int | None = None
    details: dict[str, Any] | None = None


class PongMessage(_Msg):
    """Reply to ``ping``: the client's own time back, the server's wall time (s), sim time (s)."""

    type: Literal["pong"] = "pong"
    client_time: float
    server_time: float
    t: float


class CostmapLayerMsg(_Msg):
    """The robot's local costmap window, decimated (max-pooled) to ``resolution`` (m).

    ``data_base64``: ``width * height`` uint8 costs (costmap_2d values: 0 free, 1..252
    inflated, 253 inscribed, 254 lethal, 255 unknown), row 0 = lowest y; ``origin`` is the
    world position (m) of the lower-left corner of cell (0, 0).
    """

    resolution: float
    width: int
    height: int
    origin_x: float
    origin_y: float
    data_base64: str


class LayersMessage(_Msg):
    """Extra map layers for a client that asked for them (``layers`` command), ~2 Hz.

    ``particles``: a decimated particle cloud [[x, y, theta], ...] (m, rad; map frame), [] when
    the session localises with the true pose. ``costmap`` None before the first local update.
    A key is present only for a layer the client subscribed to.
    """

    type: Literal["layers"] = "layers"
    t: float
    costmap: CostmapLayerMsg | None = None
    particles: list[tuple[float, float, float]] | None = None


ServerMessage = Annotated[
    StateMessage | HelloMessage | RoleMessage | LoaChangedMessage | GoalStatusMessage
    | CollisionMessage | TaskPromptMessage | AlertMessage | EventMessage | ErrorMessage
    | PongMessage | LayersMessage,
    Field(discriminator="type"),
]
SERVER_MESSAGE: TypeAdapter[ServerMessage] = TypeAdapter(ServerMessage)


# --------------------------------------------------------------------------------------------
# client -> server
class TeleopCommand(_Cmd):
    """Joystick command: ``v`` (m/s, +forward), ``w`` (rad/s, +CCW); clamped to the limits."""

    type: Literal["teleop"] = "teleop"
    v: FiniteFloat
    w: FiniteFloat
    seq: ClientSeq | None = None


class GoalCommand(_Cmd):
    """Click-to-goal: world-frame position (m) and heading (rad)."""

    type: Literal["goal"] = "goal"
    x: FiniteFloat
    y: FiniteFloat
    theta: FiniteFloat = 0.0
    seq: ClientSeq | None = None


class CancelGoalCommand(_Cmd):
    """Cancel the current navigation goal."""

    type: Literal["cancel_goal"] = "cancel_goal"
    seq: ClientSeq | None = None


class LoaCommand(_Cmd):
    """An LOA button press."""

    type: Literal["loa"] = "loa"
    loa: LoaName
    seq: ClientSeq | None = None


class PingCommand(_Cmd):
    """Latency probe; ``client_time`` (s, the client's clock) is echoed in the ``pong``."""

    type: Literal["ping"] = "ping"
    client_time: FiniteFloat


class TaskAnswerCommand(_Cmd):
    """Answer to the current secondary-task prompt (passed to the trial as a JSON object)."""

    type: Literal["task_answer"] = "task_answer"
    answer: dict[str, Any]
    seq: ClientSeq | None = None


class TakeOverCommand(_Cmd):
    """Take the driver lease (the previous driver becomes an observer)."""

    type: Literal["take_over"] = "take_over"


class OperatorStateCommand(_Msg):
    """Where the operator's attention is (the browser's stand-in for a head-pose camera):
    ``focus`` ``ocu`` | ``task`` (secondary-task panel) | ``other``; ``visible`` = page
    visibility; ``idle_s`` = time since the last key/pointer/gamepad input (s, >= 0)."""

    type: Literal["operator_state"] = "operator_state"
    focus: Literal["ocu", "task", "other"]
    visible: bool
    idle_s: Annotated[float, Field(ge=0.0, le=86400.0, allow_inf_nan=False)]
    seq: ClientSeq | None = None


class NegotiationCommand(_Msg):
    """Answer to the switcher's standing offer (NEMICS): ``accept`` or ``refuse``. An offer of
    one's own is an ordinary ``loa`` message."""

    type: Literal["negotiation"] = "negotiation"
    answer: Literal["accept", "refuse"]
    seq: ClientSeq | None = None


class PoseEstimateCommand(_Msg):
    """RViz "2D Pose Estimate": re-initialise the robot's localisation around this world pose
    (m, m, rad); the particle filter is reset with amcl's default initial spread. Driver only."""

    type: Literal["pose_estimate"] = "pose_estimate"
    x: FiniteFloat
    y: FiniteFloat
    theta: FiniteFloat = 0.0
    seq: ClientSeq | None = None


LayerName = Literal["costmap", "particles"]


class LayersCommand(_Msg):
    """The map layers this client wants streamed (``layers`` messages); [] stops them.

    A view subscription, allowed for observers too (it commands nothing)."""

    type: Literal["layers"] = "layers"
    layers: list[LayerName] = Field(default_factory=list, max_length=8)
    seq: ClientSeq | None = None


ClientMessage = Annotated[
    TeleopCommand | GoalCommand | CancelGoalCommand | LoaCommand | PingCommand
    | TaskAnswerCommand | TakeOverCommand | OperatorStateCommand | NegotiationCommand
    | PoseEstimateCommand | LayersCommand,
    Field(discriminator="type"),
]
CLIENT_MESSAGE: TypeAdapter[ClientMessage] = TypeAdapter(ClientMessage)
CLIENT_TYPES = frozenset(
    ("teleop", "goal", "cancel_goal", "loa", "ping", "task_answer", "take_over",
     "operator_state", "negotiation", "pose_estimate", "layers"))
DRIVER_ONLY = frozenset(("teleop", "goal", "cancel_goal", "loa", "task_answer",
                         "operator_state", "negotiation", "pose_estimate"))


class ProtocolError(Exception):
    """A client message that cannot be used; ``code`` is the ``error`` message's code."""

    def __init__(self, code: str, message: str, ref: int | None = None,
                 details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.message = message
        self.ref = ref
        self.details = details

    def to_message(self) -> ErrorMessage:
        return ErrorMessage(code=self.code, message=self.message, ref=self.ref,
                            details=self.details)


def _reject_constant(token: str) -> float:
    raise ProtocolError("non_finite", f"{token} is not a JSON number")


def _json_depth_ok(obj: Any, limit: int = 32) -> bool:
    """True when ``obj`` nests at most ``limit`` containers deep (iterative, no recursion)."""
    stack: list[tuple[Any, int]] = [(obj, 0)]
    while stack:
        o, d = stack.pop()
        if d > limit:
            return False
        if isinstance(o, dict):
            stack.extend((v, d + 1) for v in o.values())
        elif isinstance(o, list):
            stack.extend((v, d + 1) for v in o)
    return True


def _has_lone_surrogate(obj: Any) -> bool:
    """True when a string (key or value) in ``obj`` holds a lone UTF-16 surrogate: JSON's
    ``\\ud800`` escape decodes to one, and such text cannot be encoded as UTF-8 again."""
    stack: list[Any] = [obj]
    while stack:
        o = stack.pop()
        if isinstance(o, str):
            try:
                o.encode("utf-8")
            except UnicodeEncodeError:
                return True
        elif isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)
    return False


def parse_client_message(text: str) -> ClientMessage:
    """Parse and validate one client frame; raises :class:`ProtocolError` with a code.

    Codes: ``bad_json`` (not JSON / not an object), ``non_finite`` (NaN, Infinity, overflow),
    ``unknown_type``, ``invalid`` (missing or wrongly typed fields).
    """
    try:
        raw = json.loads(text, parse_constant=_reject_constant)
    except ProtocolError:
        raise
    except (ValueError, RecursionError) as exc:
        raise ProtocolError("bad_json", f"invalid JSON: {exc}") from None
    if not isinstance(raw, dict):
        raise ProtocolError("bad_json", "a message must be a JSON object")
    seq = raw.get("seq")
    ref = seq if isinstance(seq, int) and not isinstance(seq, bool) else None
    mtype = raw.get("type")
    if not isinstance(mtype, str):
        raise ProtocolError("invalid", "missing string field 'type'", ref)
    if mtype not in CLIENT_TYPES:
        raise ProtocolError("unknown_type", f"unknown message type {mtype[:40]!r}", ref,
                            {"known": sorted(CLIENT_TYPES)})
    if not _json_depth_ok(raw):
        raise ProtocolError("invalid", "message nested too deeply", ref)
    if ("\\u" in text or not text.isascii()) and _has_lone_surrogate(raw):
        raise ProtocolError("invalid", "text holds a lone UTF-16 surrogate (not valid "
                                       "Unicode)", ref)
    try:
        return CLIENT_MESSAGE.validate_python(raw)
    except ValidationError as exc:
        errors = exc.errors(include_url=False, include_input=False)
        non_finite = any(e["type"] == "finite_number" for e in errors)
        problems = [f"{'.'.join(str(p) for p in e['loc'][1:]) or 'message'}: {e['msg']}"
                    for e in errors]
        code = "non_finite" if non_finite else "invalid"
        raise ProtocolError(code, "; ".join(problems)[:500], ref) from None


def finite(x: float) -> float:
    """``x`` if finite else 0.0 (outgoing numbers must be valid JSON)."""
    return x if math.isfinite(x) else 0.0
