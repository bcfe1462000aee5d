"""The live Foxglove view (``serve --foxglove-port``): a real OCU server, a real Foxglove
WebSocket client (the foxglove.sdk.v1 protocol over ``websockets``), every received message
validated against the official Foxglove JSON schemas; the view follows a new session."""

from __future__ import annotations

import asyncio
import json
import struct
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import pytest

from tests.server_fixture import LiveServer, run, test_settings
from tests.test_mcap_export import _no_constants, _strict

pytest.importorskip("foxglove")
jsonschema = pytest.importorskip("jsonschema")
websockets = pytest.importorskip("websockets")

SCHEMAS = Path(__file__).parent / "data" / "foxglove_schemas"


@pytest.fixture(scope="module", params=["in-process", "workers"])
def server(request: pytest.FixtureRequest) -> Any:
    """The server with the live view; its sessions in-process, or in a worker process (the
    worker runs the feed and sends the messages to the front's Foxglove server)."""
    workers = 1 if request.param == "workers" else 0
    srv = LiveServer(test_settings(arena="sim_maze", mode="hi", foxglove_port=0,
                                   workers=workers))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


async def _collect(port: int, until: Any, timeout: float = 20.0) -> tuple[dict[str, Any],
                                                                          dict[str, list[Any]]]:
    """Subscribe to every advertised channel; collect (log time, JSON) per topic until
    ``until(msgs)`` is true."""
    url = f"ws://127.0.0.1:{port}"
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"],
                                  max_size=None) as ws:
        channels: dict[int, dict[str, Any]] = {}
        subs: dict[int, int] = {}
        msgs: dict[str, list[Any]] = defaultdict(list)
        end = time.monotonic() + timeout
        while time.monotonic() < end and not (channels and until(msgs)):
            frame = await asyncio.wait_for(ws.recv(), timeout=end - time.monotonic())
            if isinstance(frame, str):
                op = json.loads(frame)
                if op["op"] == "advertise":
                    new = []
                    for ch in op["channels"]:
                        channels[ch["id"]] = ch
                        sid = len(subs) + 1
                        subs[sid] = ch["id"]
                        new.append({"id": sid, "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if frame[0] == 0x02:  # the server's time (the session's simulated time)
                continue
            assert frame[0] == 0x01  # message data
            sid, log_time = struct.unpack_from("<IQ", frame, 1)
            ch = channels[subs[sid]]
            msgs[ch["topic"]].append((log_time, json.loads(frame[13:],
                                                           parse_constant=_no_constants), ch))
        return {c["topic"]: c for c in channels.values()}, msgs


def _validate(channels: dict[str, Any], msgs: dict[str, list[Any]]) -> int:
    n = 0
    for topic, rows in msgs.items():
        ch = channels[topic]
        assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
        if ch["schemaName"].startswith("foxglove."):
            official = json.loads((SCHEMAS / f"{ch['schemaName'][9:]}.json").read_bytes())
            assert json.loads(ch["schema"]) == official
            v = jsonschema.Draft202012Validator(_strict(official))
        else:
            v = jsonschema.Draft202012Validator(json.loads(ch["schema"]))
        for log_time, data, _ in rows:
            errors = [e.message for e in v.iter_errors(data)]
            assert not errors, (topic, errors[:3])
            if "timestamp" in data and topic != "/map" and topic != "/world":
                ts = data["timestamp"]
                assert log_time == ts["sec"] * 1_000_000_000 + ts["nsec"]
            n += 1
    return n


def test_live_channels_validate(server: LiveServer) -> None:
    live = server.app.state.foxglove
    assert live is not None and live.port > 0
    need = {"/map", "/world", "/tf_static", "/tf", "/scan", "/ocu/state", "/robot/pose"}
    channels, msgs = run(_collect(live.port, lambda m: need <= set(m) and len(m["/tf"]) >= 10))
    assert set(channels) == {"/map", "/world", "/tf_static", "/tf", "/scan", "/plan", "/goal",
                             "/robot/pose", "/robot/pose_estimate", "/log", "/ocu/state",
                             "/ocu/events"}
    assert need <= set(msgs)
    assert _validate(channels, msgs) > 20
    occ = server.app.state.manager.get("default").arena.static_map
    grid = msgs["/map"][-1][1]  # latched: sent again to a client that subscribes late
    assert grid["column_count"] == occ.width
    scan = msgs["/scan"][-1][1]
    assert scan["frame_id"] == "laser" and len(scan["ranges"]) == 271
    state = msgs["/ocu/state"][-1][1]
    assert state["loa"] in ("teleoperation", "autonomy", "stop") and state["t"] > 0
    tfs = {t["child_frame_id"] for _, m, _ in msgs["/tf"] for t in m["transforms"]}
    assert tfs == {"base_link", "base_link_truth"}
    in_worker = server.app.state.settings.workers > 0
    assert (live.watched.trial is None) == in_worker  # a worker session: its feed ran there
    assert live.errors == 0


def test_live_view_follows_a_new_session(server: LiveServer) -> None:
    live = server.app.state.foxglove
    sid = server.create_session(arena="training", mode="hi", seed=2)
    try:
        deadline = time.monotonic() + 10
        while live.watched is None or live.watched.id != sid:
            assert time.monotonic() < deadline, "the view did not switch"
            time.sleep(0.1)
        occ = server.app.state.manager.get(sid).arena.static_map
        _, msgs = run(_collect(live.port, lambda m: "/map" in m and "/ocu/state" in m))
        assert msgs["/map"][-1][1]["column_count"] == occ.width
        assert live.errors == 0
    finally:
        server.delete_session(sid)
    deadline = time.monotonic() + 10
    while live.watched is None or live.watched.id != "default":
        assert time.monotonic() < deadline, "the view did not fall back to the default"
        time.sleep(0.1)
    # the default session's messages flow again (a worker was told to watch it again)
    _, msgs = run(_collect(live.port, lambda m: len(m["/ocu/state"]) >= 5))
    assert len(msgs["/ocu/state"]) >= 5 and msgs["/map"]
