"""The switcher plugins' protocol messages: validation, and their path through a live session
(real server, real WebSocket)."""

from __future__ import annotations

import json

import pytest
from server_fixture import run

from ocu_server.api.protocol import (
    NegotiationCommand,
    OperatorStateCommand,
    ProtocolError,
    parse_client_message,
)


def test_operator_state_and_negotiation_parse() -> None:
    m = parse_client_message('{"type": "operator_state", "focus": "task", "visible": false, '
                             '"idle_s": 3.5, "seq": 4}')
    assert isinstance(m, OperatorStateCommand) and m.focus == "task" and not m.visible
    n = parse_client_message('{"type": "negotiation", "answer": "refuse"}')
    assert isinstance(n, NegotiationCommand) and n.answer == "refuse"


@pytest.mark.parametrize("text", [
    '{"type": "operator_state", "focus": "elsewhere", "visible": true, "idle_s": 0}',
    '{"type": "operator_state", "focus": "ocu", "visible": true, "idle_s": -1}',
    '{"type": "operator_state", "focus": "ocu", "visible": true}',
    '{"type": "negotiation", "answer": "maybe"}',
    '{"type": "negotiation"}',
    '{"type": "loa", "loa": "sharedx"}',
])
def test_bad_plugin_messages_are_invalid(text: str) -> None:
    with pytest.raises(ProtocolError) as info:
        parse_client_message(text)
    assert info.value.code == "invalid"


def test_live_session_takes_operator_state_and_refuses_a_stray_answer(live_server) -> None:  # type: ignore[no-untyped-def]
    from websockets.asyncio.client import connect as ws_connect

    sid = live_server.create_session(arena="usar_office", mode="mi", switcher="nemics")

    async def go() -> tuple[dict[str, object], dict[str, object]]:
        url = live_server.url.replace("http", "ws") + f"/ws/sessions/{sid}"
        async with ws_connect(url, origin=live_server.url) as ws:  # type: ignore[arg-type]
            await ws.send(json.dumps({"type": "operator_state", "focus": "task",
                                      "visible": True, "idle_s": 0.0, "seq": 1}))
            await ws.send(json.dumps({"type": "negotiation", "answer": "accept", "seq": 2}))
            err: dict[str, object] = {}
            state: dict[str, object] = {}
            for _ in range(400):
                m = json.loads(await ws.recv())
                if m["type"] == "error" and m.get("code") == "negotiation_refused":
                    err = m
                if m["type"] == "state" and (m.get("operator_state") or {}).get("focus") == "task":
                    state = m
                if err and state:
                    break
            return err, state

    err, state = run(go())
    assert err.get("ref") == 2 and "no offer" in str(err.get("message"))
    ops = state["operator_state"]
    assert isinstance(ops, dict) and ops["source"] == "browser"
    neg = state["negotiation"]
    assert isinstance(neg, dict) and neg["phase"] in ("disabled", "enabled")
    live_server.delete_session(sid)
