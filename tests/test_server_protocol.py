"""Protocol v1 units: message validation, encoding, origin check, rate limiter (no server)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from server_fixture import run

from ocu_server.api.encode import event_messages, jsonable, path_msg, scan_msg
from ocu_server.api.protocol import (
    CLIENT_TYPES,
    SERVER_MESSAGE,
    GoalCommand,
    LoaChangedMessage,
    ProtocolError,
    TeleopCommand,
    parse_client_message,
)
from ocu_server.api.settings import ServerSettings
from ocu_server.api.timing import RingStats, TokenBucket
from ocu_server.api.ws import origin_allowed
from ocu_server.geometry import Pose2D
from ocu_server.trial.types import Event, ScanSnapshot


def _code(text: str) -> str:
    with pytest.raises(ProtocolError) as info:
        parse_client_message(text)
    code: str = info.value.code
    return code


def test_server_protocol_valid_messages_parse() -> None:
    m = parse_client_message('{"type": "teleop", "v": 0.2, "w": -0.1, "seq": 7}')
    assert isinstance(m, TeleopCommand)
    assert (m.v, m.w, m.seq) == (0.2, -0.1, 7)
    g = parse_client_message('{"type": "goal", "x": 1, "y": 2}')
    assert isinstance(g, GoalCommand)
    assert g.theta == 0.0
    for text in ('{"type": "loa", "loa": "stop"}', '{"type": "ping", "client_time": 1.5}',
                 '{"type": "take_over"}', '{"type": "cancel_goal"}',
                 '{"type": "task_answer", "answer": {"id": 3, "answer": "same"}}'):
        assert parse_client_message(text).type in CLIENT_TYPES


@pytest.mark.parametrize(("text", "code"), [
    ("{not json", "bad_json"),
    ("[1, 2, 3]", "bad_json"),
    ('"teleop"', "bad_json"),
    ('{"type": "fly", "v": 1}', "unknown_type"),
    ('{"v": 1, "w": 0}', "invalid"),
    ('{"type": 3}', "invalid"),
    ('{"type": "teleop", "v": 0.1}', "invalid"),
    ('{"type": "teleop", "v": "fast", "w": 0}', "invalid"),
    ('{"type": "teleop", "v": 0.1, "w": 0, "extra": 1}', "invalid"),
    ('{"type": "loa", "loa": "warp"}', "invalid"),
    ('{"type": "teleop", "v": NaN, "w": 0}', "non_finite"),
    ('{"type": "teleop", "v": Infinity, "w": 0}', "non_finite"),
    ('{"type": "goal", "x": -Infinity, "y": 0}', "non_finite"),
    ('{"type": "teleop", "v": 1e999, "w": 0}', "non_finite"),
    ('{"type": "teleop", "v": 0, "w": 0, "seq": -1}', "invalid"),
    ('{"type": "task_answer", "answer": ' + "[" * 100 + "]" * 100 + "}", "invalid"),
])
def test_server_protocol_bad_input_codes(text: str, code: str) -> None:
    assert _code(text) == code


def test_server_protocol_error_echoes_seq() -> None:
    with pytest.raises(ProtocolError) as info:
        parse_client_message('{"type": "teleop", "v": 0.1, "seq": 42}')
    assert info.value.ref == 42
    assert "w" in info.value.message


def test_server_protocol_scan_decimation_and_quantisation() -> None:
    n = 1081
    inc = math.radians(0.25)
    ranges = np.linspace(0.5, 10.0, n)
    ranges[5] = np.inf
    scan = ScanSnapshot(t=1.0, angle_min=-math.radians(135), angle_increment=inc,
                        range_max=30.0, ranges=ranges, laser_pose=Pose2D(1.0, 2.0, 0.5))
    m = scan_msg(scan, 271)
    assert len(m.ranges) == 271  # 1081 = 270 * 4 + 1 beams: every fourth
    assert m.angle_increment == pytest.approx(4 * inc)
    last_angle = m.angle_min + (len(m.ranges) - 1) * m.angle_increment
    assert last_angle == pytest.approx(math.radians(135), abs=1e-6)
    assert m.ranges[0] == 50
    assert m.ranges[-1] == 1000
    assert m.ranges[1] == round(ranges[4] * 100)
    full = scan_msg(scan, 4096)
    assert len(full.ranges) == n
    assert full.ranges[5] == 3000  # inf -> range_max, in cm


def test_server_protocol_path_is_simplified_within_tolerance() -> None:
    xs = np.linspace(0.0, 4.0, 161)
    path = np.column_stack([xs, np.where(xs < 2.0, 0.0, xs - 2.0)])  # straight, then 45 deg
    m = path_msg(path, 3)
    assert m.version == 3
    assert len(m.points) <= 4
    assert m.points[0] == (0.0, 0.0)
    assert m.points[-1] == (4.0, 2.0)
    assert path_msg(None, 0).points == []


def test_server_protocol_loa_event_becomes_change_and_alert() -> None:
    ev = Event(t=12.5, type="loa_changed",
               data={"initiator": "emics", "previous": "teleoperation", "new": "autonomy",
                     "reason": "error large", "error_ema": np.float64(0.08),
                     "rule_activations": [("r2", 1.0)]})
    msgs = event_messages(ev)
    change = msgs[0]
    assert isinstance(change, LoaChangedMessage)
    assert (change.initiator, change.previous, change.new) == ("emics", "teleoperation",
                                                               "autonomy")
    assert change.reasons is not None
    assert change.reasons["error_ema"] == pytest.approx(0.08)
    alert = msgs[1]
    assert alert.type == "alert"
    assert alert.speech == "autonomy"
    for m in msgs:  # round trip through the server-message union
        assert SERVER_MESSAGE.validate_json(m.model_dump_json()).type == m.type


def test_server_protocol_other_events_are_generic() -> None:
    msgs = event_messages(Event(t=1.0, type="region", data={"region": "noise1",
                                                             "entered": True}))
    assert msgs[0].type == "event"
    dumped = json.loads(msgs[0].model_dump_json())
    assert dumped["name"] == "region"
    assert dumped["data"] == {"region": "noise1", "entered": True}
    deadman = event_messages(Event(t=2.0, type="deadman", data={"reason": "x"}))
    assert [m.type for m in deadman] == ["event", "alert"]


def test_server_protocol_jsonable_handles_numpy_and_nan() -> None:
    out = jsonable({"a": np.arange(3), "b": (np.float32(1.5), float("nan")), "c": Pose2D(1, 2)})
    assert out == {"a": [0, 1, 2], "b": [1.5, None], "c": {"x": 1, "y": 2, "theta": 0.0}}
    json.dumps(out, allow_nan=False)


def test_server_protocol_origin_check() -> None:
    local = ServerSettings()
    assert origin_allowed(None, "127.0.0.1:8000", local)
    assert origin_allowed("http://127.0.0.1:8000", "127.0.0.1:8000", local)
    assert origin_allowed("http://localhost:8000", "localhost:8000", local)
    assert not origin_allowed("http://evil.example", "127.0.0.1:8000", local)
    assert not origin_allowed("http://127.0.0.1:9999", "127.0.0.1:8000", local)
    assert not origin_allowed("null", "127.0.0.1:8000", local)
    # DNS rebinding: same-origin, but a non-loopback name while bound to loopback
    assert not origin_allowed("http://evil.example:8000", "evil.example:8000", local)
    public = ServerSettings(host="0.0.0.0")
    assert origin_allowed("http://ocu.lab:8000", "ocu.lab:8000", public)
    assert origin_allowed("http://ocu.lab", "ocu.lab:80", public)
    assert not origin_allowed("https://ocu.lab", "ocu.lab:80", public)
    extra = ServerSettings(allowed_origins=["http://localhost:5173"])
    assert origin_allowed("http://localhost:5173", "127.0.0.1:8000", extra)


def test_server_protocol_token_bucket_refills_at_rate() -> None:
    b = TokenBucket(rate=100.0, burst=100.0, now=0.0)
    assert sum(b.take(0.0) for _ in range(150)) == 100
    assert not b.take(0.0)
    assert sum(b.take(0.5) for _ in range(100)) == 50  # 0.5 s at 100/s
    assert sum(b.take(10.0) for _ in range(500)) == 100  # capped at the burst


def test_server_protocol_ring_stats_percentiles() -> None:
    r = RingStats(capacity=100)
    for i in range(250):
        r.add(float(i))
    assert r.count == 250
    assert r.max == 249.0
    assert r.percentile(0) == 150.0  # only the last 100 samples are kept
    assert r.percentile(100) == 249.0
    assert r.values().tolist() == [float(i) for i in range(150, 250)]  # oldest first


def test_server_protocol_doc_examples_are_valid_messages() -> None:
    """Every JSON example in docs/protocol.md is a valid client or server message."""
    import re
    from pathlib import Path

    from pydantic import ValidationError

    from ocu_server.api.protocol import CLIENT_MESSAGE

    doc = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text()
    blocks = re.findall(r"```json\n(.*?)```", doc, flags=re.S)
    assert len(blocks) >= 18
    seen: set[str] = set()
    for text in blocks:
        obj = json.loads(text)
        try:
            seen.add(SERVER_MESSAGE.validate_python(obj).type)
        except ValidationError:
            seen.add(CLIENT_MESSAGE.validate_python(obj).type)
    assert seen >= CLIENT_TYPES
    assert {"hello", "state", "loa_changed", "alert", "goal_status", "collision", "task_prompt",
            "event", "role", "pong", "error"} <= seen


def test_server_protocol_slow_client_drops_oldest_state_frames() -> None:
    from ocu_server.api.session import ClientConn

    c = ClientConn("x", limit=4)
    for i in range(4):
        c.send(f"state{i}", droppable=True)
    c.send("event", droppable=False)  # never dropped, even over the limit
    c.send("state4", droppable=True)  # drops the oldest queued state frame
    queued = [text for text, _ in c._outbox]
    assert queued == ["state1", "state2", "state3", "event", "state4"]
    assert c.dropped_states == 1


def test_server_protocol_serve_arguments() -> None:
    import argparse

    from ocu_server.api.serve import add_serve_arguments, server_url

    p = argparse.ArgumentParser()
    add_serve_arguments(p)
    a = p.parse_args([])
    assert (a.host, a.port, a.arena, a.mode, a.switcher) == ("127.0.0.1", 8000, "sim_maze",
                                                             "mi", "fuzzy")
    assert not a.open_browser
    a = p.parse_args(["--host", "0.0.0.0", "--port", "9000", "--mode", "hi", "--open"])
    assert (a.host, a.port, a.mode, a.open_browser) == ("0.0.0.0", 9000, "hi", True)
    with pytest.raises(SystemExit):
        p.parse_args(["--mode", "warp"])
    assert server_url("0.0.0.0", 8000) == "http://127.0.0.1:8000/"
    assert server_url("::1", 8000) == "http://[::1]:8000/"
    assert ServerSettings().loopback
    assert not ServerSettings(host="0.0.0.0").loopback


def test_server_protocol_client_ws_url() -> None:
    from ocu_server.client import ws_url

    assert ws_url("http://127.0.0.1:8000", "default") == "ws://127.0.0.1:8000/ws/sessions/default"
    assert ws_url("https://lab.example/ocu/", "s1", role="observer") == \
        "wss://lab.example/ocu/ws/sessions/s1?role=observer"
    assert ws_url("ws://h:1", "x") == "ws://h:1/ws/sessions/x"
    with pytest.raises(ValueError):
        ws_url("ftp://h", "x")


def test_server_protocol_encoded_trial_state_validates() -> None:
    """Frames built without validation (model_construct) still satisfy the schema."""
    from ocu_server.api.encode import state_message
    from ocu_server.api.protocol import StateMessage
    from ocu_server.arena import load_arena
    from ocu_server.geometry import Twist2D
    from ocu_server.trial import Trial, TrialConfig
    from ocu_server.trial.types import OperatorInput

    trial = Trial(load_arena("training"), TrialConfig(mode="mi"), seed=0)
    trial.step(OperatorInput(goal=Pose2D(0.8, 2.0, 1.57)))
    for _ in range(9):
        trial.step(OperatorInput(teleop=Twist2D(0.1, 0.0)))
    s = trial.snapshot()
    assert s.scan is not None
    msg = state_message(s, scan_msg(s.scan, 271), path_msg(s.path, s.path_version), 9)
    text = msg.model_dump_json()
    back = StateMessage.model_validate_json(text)
    assert back.seq == s.tick == 10
    assert back.t == pytest.approx(s.t)
    assert back.pose.x == pytest.approx(s.pose.x, abs=1e-4)
    assert back.loa == "teleoperation"
    assert back.goal is not None
    assert back.path is not None
    assert back.scan is not None
    assert back.ack == 9
    assert json.loads(text)["mode"] == "mi"


def test_server_protocol_sender_gives_up_on_a_stuck_client(monkeypatch: pytest.MonkeyPatch) -> None:
    import asyncio

    from ocu_server.api import session as session_mod
    from ocu_server.api.session import CLOSE_TOO_SLOW, ClientConn

    monkeypatch.setattr(session_mod, "SEND_TIMEOUT_S", 0.05)
    closed: list[int] = []

    async def stuck(_text: str) -> None:
        await asyncio.sleep(3600)  # the client never reads: the write never completes

    async def close(code: int, _reason: str) -> None:
        closed.append(code)

    async def scenario() -> None:
        c = ClientConn("x", limit=4)
        c.send("hello")
        await asyncio.wait_for(c.run_sender(stuck, close), 5.0)

    run(scenario(), timeout=10.0)
    assert closed == [CLOSE_TOO_SLOW]
