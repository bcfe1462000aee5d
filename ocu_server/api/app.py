"""The FastAPI application: REST under ``/api``, WebSockets under ``/ws``, the UI at ``/``."""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.middleware.trustedhost import TrustedHostMiddleware

from ocu_server import __version__
from ocu_server.api import rest, ws
from ocu_server.api.docs_assets import install_offline_docs
from ocu_server.api.experimenter import install_experimenter
from ocu_server.api.manager import SessionManager
from ocu_server.api.settings import ServerSettings

log = logging.getLogger("ocu_server.api")

_FALLBACK_PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>ocu-sim</title></head>
<body><h1>ocu-sim server</h1><p>The web UI folder was not found. The API is at
<a href="/docs">/docs</a>; sessions at <a href="/api/sessions">/api/sessions</a>.</p></body></html>
"""


def _install_camera(app: FastAPI, settings: ServerSettings) -> bool:
    """Add the robot-camera endpoint when its module is importable (it is optional)."""
    try:
        from ocu_server.api.camera import install_camera
    except Exception as exc:  # an optional feature must never stop the server
        log.warning("robot camera view unavailable: %s", exc)
        return False
    from ocu_server.api.camera import CameraConfig

    install_camera(app, enabled=settings.camera, host=settings.host,
                   config=CameraConfig(first_port=settings.camera_port))
    return True


def create_app(settings: ServerSettings | None = None) -> FastAPI:
    """Build the app. At start-up it creates the default session (``settings.default_session``,
    ``"default"`` unless disabled) for ``settings.arena``; at shutdown it stops every session."""
    settings = settings or ServerSettings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.started = time.monotonic()
        app.state.loop = asyncio.get_running_loop()  # for callers on other threads
        if settings.default_session:
            await app.state.manager.create(settings.arena, settings.mode, settings.switcher,
                                           settings.seed, session_id=settings.default_session)
        try:
            yield
        finally:
            if camera_installed:
                from ocu_server.api.camera import close_camera

                await asyncio.to_thread(close_camera, app)
            await app.state.manager.close_all()
            app.state.experiment.close()

    app = FastAPI(title="ocu-sim OCU server", version=__version__, lifespan=lifespan,
                  description="Real-time Operator Control Unit sessions; WebSocket protocol v1 "
                              "at /ws/sessions/{id} (see docs/protocol.md).")
    app.state.settings = settings
    app.state.manager = SessionManager(settings)
    app.state.started = time.monotonic()
    if settings.loopback:
        # DNS-rebinding guard: a loopback server answers only to loopback host names.
        app.add_middleware(TrustedHostMiddleware,
                           allowed_hosts=["127.0.0.1", "localhost", "::1", "[::1]",
                                          *settings.allowed_hosts])
    app.include_router(rest.router)
    install_experimenter(app, settings)
    app.include_router(ws.router)
    install_offline_docs(app)  # /docs with local Swagger UI assets (works offline)
    camera_installed = _install_camera(app, settings)
    if settings.web_dir.is_dir():
        app.mount("/", StaticFiles(directory=settings.web_dir, html=True), name="web")
    else:
        log.warning("web UI folder %s not found; serving a placeholder at /", settings.web_dir)

        @app.get("/", include_in_schema=False)
        async def index() -> HTMLResponse:
            return HTMLResponse(_FALLBACK_PAGE)

    return app
