"""The server's outer guard (pure ASGI middleware, before any routing or body parsing).

- ``Host`` check (DNS-rebinding guard) on HTTP and WebSocket requests: on loopback only loopback
  names (plus ``allowed_hosts``); on any other address IP literals, ``localhost`` and the
  ``allowed_hosts`` (``--allowed-host`` / ``$OCU_SIM_ALLOWED_HOSTS``). A DNS name that is not
  listed is refused (400): that is exactly what a rebinding attack sends.
- REST request bodies: larger than ``max_body_bytes`` -> 413 before anything is parsed (by
  ``Content-Length`` or while streaming); a JSON body with ``NaN`` / ``Infinity`` -> 422.
- Optional operator token (``operator_token``): WebSockets and ``/api`` (except ``/api/health``
  and the experimenter's own token-protected ``/api/experiment``) need it, as ``?token=``, a
  ``Bearer`` header or the cookie a page load with ``?token=`` sets (so the page's own requests
  carry it without script changes).
- Response headers on every HTTP response: ``X-Content-Type-Options: nosniff``,
  ``X-Frame-Options: SAMEORIGIN`` and a Content-Security-Policy.

Hand-written because Starlette's ``TrustedHostMiddleware`` has no "IP literals" rule and no
middleware of it caps streamed bodies.
"""

from __future__ import annotations

import ipaddress
import json
import secrets
from collections.abc import Awaitable, Callable, MutableMapping
from http.cookies import SimpleCookie
from typing import Any
from urllib.parse import parse_qs

from ocu_server.api.settings import LOOPBACK_HOSTS, ServerSettings

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

TOKEN_COOKIE = "ocu_operator_token"
CLOSE_UNAUTHORIZED = 4401

# The page and the console use same-origin scripts and styles (some inline), data:/blob:
# images, WebSockets to this server, and frame the robot-camera (viser) view from another port
# of this host, or the OCU page itself (the console's watch view).
CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' "
       "'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
       "connect-src 'self'; frame-src 'self' http: https:; worker-src 'self' blob:; "
       "object-src 'none'; base-uri 'self'; form-action 'self'; frame-ancestors 'self'")
SECURITY_HEADERS = [(b"x-content-type-options", b"nosniff"), (b"x-frame-options", b"SAMEORIGIN"),
                    (b"content-security-policy", CSP.encode()),
                    (b"referrer-policy", b"same-origin")]


def host_name(host_header: str) -> str:
    """The name part of a ``Host`` header (no port, no IPv6 brackets), lower case."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h
    if h.count(":") == 1:
        h = h.split(":", 1)[0]
    return h


def host_allowed(host_header: str | None, settings: ServerSettings) -> bool:
    """Whether a request's ``Host`` may reach this server (see the module docstring)."""
    if not host_header:
        return False
    name = host_name(host_header)
    allowed = {h.lower() for h in settings.allowed_hosts}
    if "*" in allowed or name in allowed:
        return True
    if name in LOOPBACK_HOSTS:
        return True
    if settings.loopback:
        return False
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True  # an IP literal cannot be rebound by DNS


def _token_of(scope: Scope) -> str | None:
    qs = parse_qs(scope.get("query_string", b"").decode("latin-1"))
    if qs.get("token"):
        return str(qs["token"][0])
    for k, v in scope.get("headers", []):
        if k == b"authorization":
            scheme, _, value = v.decode("latin-1").partition(" ")
            if scheme.lower() == "bearer" and value.strip():
                return str(value).strip()
        elif k == b"cookie":
            morsel = SimpleCookie(v.decode("latin-1")).get(TOKEN_COOKIE)
            if morsel is not None:
                return morsel.value
    return None


def _header(scope: Scope, name: bytes) -> str | None:
    for k, v in scope.get("headers", []):
        if k == name:
            return str(v.decode("latin-1"))
    return None


def _needs_token(path: str) -> bool:
    if path.startswith("/ws/"):
        return True
    return path.startswith("/api/") and path != "/api/health" \
        and not path.startswith("/api/experiment/") and path != "/api/experiment"


def _reject_constant(token: str) -> float:
    raise ValueError(f"{token} is not a JSON number")


class Guard:
    """The ASGI middleware; wrap the app with ``Guard(app, settings)``."""

    def __init__(self, app: ASGIApp, settings: ServerSettings) -> None:
        self.app = app
        self.settings = settings

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        if not host_allowed(_header(scope, b"host"), self.settings):
            await self._refuse(scope, receive, send, 400, "Invalid host header")
            return
        path = str(scope.get("path", ""))
        token = self.settings.operator_token
        got = _token_of(scope) if token else None
        if token and _needs_token(path) and not (
                got is not None and secrets.compare_digest(got.encode(), token.encode())):
            await self._refuse(scope, receive, send, 401,
                               "missing or wrong operator token (open the join link the "
                               "server printed, or pass ?token=)")
            return
        if kind == "websocket":
            await self.app(scope, receive, send)
            return
        set_cookie = bool(token and got is not None and secrets.compare_digest(
            got.encode(), token.encode()) and scope.get("method") == "GET")
        send = self._with_headers(send, set_cookie)
        if scope.get("method") in ("POST", "PUT", "PATCH") and path.startswith("/api"):
            body = await self._read_body(scope, receive, send)
            if body is None:
                return
            replay = self._replay(body, receive)
            await self.app(scope, replay, send)
            return
        await self.app(scope, receive, send)

    def _with_headers(self, send: Send, set_cookie: bool) -> Send:
        token = self.settings.operator_token

        async def wrapped(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {k.lower() for k, _ in headers}
                headers.extend(h for h in SECURITY_HEADERS if h[0] not in present)
                if set_cookie and token:
                    headers.append((b"set-cookie", f"{TOKEN_COOKIE}={token}; Path=/; HttpOnly; "
                                                   "SameSite=Strict".encode()))
                message["headers"] = headers
            await send(message)

        return wrapped

    async def _read_body(self, scope: Scope, receive: Receive, send: Send) -> bytes | None:
        """The whole body, or None after answering 413 / 422."""
        cap = self.settings.max_body_bytes
        length = _header(scope, b"content-length")
        if length is not None and length.isdigit() and int(length) > cap:
            await self._json(send, 413, f"request body larger than {cap} bytes")
            return None
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                return None
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > cap:
                await self._json(send, 413, f"request body larger than {cap} bytes")
                return None
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        ctype = (_header(scope, b"content-type") or "").lower()
        if body and "json" in ctype:
            try:
                json.loads(body, parse_constant=_reject_constant)
            except ValueError as exc:
                if "not a JSON number" in str(exc):
                    await self._json(send, 422, f"invalid JSON body: {exc}")
                    return None
                # other JSON errors: FastAPI answers them (422) as usual
        return body

    @staticmethod
    def _replay(body: bytes, receive: Receive) -> Receive:
        sent = False

        async def replay() -> Message:
            nonlocal sent
            if not sent:
                sent = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay

    @staticmethod
    async def _json(send: Send, status: int, detail: str) -> None:
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"),
                                (b"content-length", str(len(body)).encode()),
                                (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def _refuse(self, scope: Scope, receive: Receive, send: Send, status: int,
                      detail: str) -> None:
        if scope["type"] == "websocket":
            await receive()  # websocket.connect
            # Close the handshake: the client sees an HTTP 403 (ASGI websocket.close before
            # accept); the code tells tests and logs why.
            await send({"type": "websocket.close",
                        "code": CLOSE_UNAUTHORIZED if status == 401 else 4400})
            return
        await self._json(self._with_headers(send, False), status, detail)
