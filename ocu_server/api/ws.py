"""``WS /ws/sessions/{id}``: origin check, driver lease, input validation and rate limiting.

Close codes: 4403 cross-site ``Origin``, 4404 unknown session, 4409 session full,
4410 session closed, 4008 client too slow, 1009 frame larger than ``ws_max_size``.
"""

from __future__ import annotations

import asyncio
from urllib.parse import urlsplit

from fastapi import APIRouter, WebSocket, WebSocketDisconnect

from ocu_server.api.manager import SessionManager
from ocu_server.api.protocol import ErrorMessage, ProtocolError, parse_client_message
from ocu_server.api.settings import LOOPBACK_HOSTS, ServerSettings
from ocu_server.api.timing import TokenBucket

router = APIRouter()

CLOSE_FORBIDDEN_ORIGIN = 4403
CLOSE_NOT_FOUND = 4404
CLOSE_FULL = 4409
RATE_ERROR_INTERVAL_S = 1.0  # at most one rate_limited error per second per client


def _host_port(netloc: str, scheme: str) -> tuple[str, int | None]:
    try:
        parts = urlsplit(f"{scheme}://{netloc}")
        port = parts.port
    except ValueError:
        return netloc.lower(), None
    if port is None:
        port = 443 if scheme in ("https", "wss") else 80
    return (parts.hostname or "").lower(), port


def origin_allowed(origin: str | None, host_header: str | None, settings: ServerSettings) -> bool:
    """Same-origin check against cross-site WebSocket hijacking.

    No ``Origin`` (a non-browser client) is allowed. Otherwise the origin must be listed in
    ``allowed_origins`` or name the host the request was sent to (``Host``); when the server
    binds loopback the origin must also be a loopback name (DNS-rebinding guard).
    """
    if origin is None:
        return True
    if origin in settings.allowed_origins:
        return True
    parts = urlsplit(origin)
    if parts.scheme not in ("http", "https") or not parts.netloc or host_header is None:
        return False
    if _host_port(parts.netloc, parts.scheme) != _host_port(host_header, parts.scheme):
        return False
    return not settings.loopback or (parts.hostname or "").lower() in LOOPBACK_HOSTS


@router.websocket("/ws/sessions/{session_id}")
async def session_socket(websocket: WebSocket, session_id: str) -> None:
    """One client of a session. ``?role=observer`` joins without taking a free driver lease."""
    settings: ServerSettings = websocket.app.state.settings
    manager: SessionManager = websocket.app.state.manager
    if not origin_allowed(websocket.headers.get("origin"), websocket.headers.get("host"),
                          settings):
        await websocket.accept()
        await websocket.close(CLOSE_FORBIDDEN_ORIGIN, "cross-origin WebSocket refused")
        return
    session = manager.get(session_id)
    if session is None or session.closed:
        await websocket.accept()
        await websocket.close(CLOSE_NOT_FOUND, f"no session {session_id[:64]}")
        return
    if len(session.clients) >= settings.max_clients_per_session:
        await websocket.accept()
        await websocket.close(CLOSE_FULL, "session full")
        return
    await websocket.accept()
    client = session.attach(want_observer=websocket.query_params.get("role") == "observer")
    sender = asyncio.create_task(client.run_sender(websocket.send_text, websocket.close))
    loop = asyncio.get_running_loop()
    bucket = TokenBucket(settings.rate_limit_per_s, settings.rate_limit_burst, loop.time())
    last_rate_error = -1e9
    try:
        while True:
            raw = await websocket.receive()
            if raw["type"] == "websocket.disconnect":
                break
            now = loop.time()
            if not bucket.take(now):
                if now - last_rate_error >= RATE_ERROR_INTERVAL_S:
                    last_rate_error = now
                    client.send(ErrorMessage(
                        code="rate_limited",
                        message=f"more than {settings.rate_limit_per_s:g} messages/s: "
                                "messages are being dropped").model_dump_json())
                continue
            text = raw.get("text")
            if text is None:
                client.send(ErrorMessage(code="bad_frame", message="binary frames are not "
                                         "part of the protocol; send JSON text").model_dump_json())
                continue
            if len(text) > settings.max_frame_bytes or \
                    len(text.encode("utf-8")) > settings.max_frame_bytes:
                too_large = ErrorMessage(
                    code="too_large", message=f"frame larger than {settings.max_frame_bytes} bytes")
                client.send(too_large.model_dump_json())
                continue
            try:
                msg = parse_client_message(text)
            except ProtocolError as exc:
                client.send(exc.to_message().model_dump_json())
                continue
            if session.closed:
                break
            for reply in session.submit(client, msg):
                client.send(reply.model_dump_json())
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        session.detach(client)
        if not sender.done():
            sender.cancel()
