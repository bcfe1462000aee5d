"""``/docs`` and ``/redoc`` without the internet: their pages load Swagger UI 5 / ReDoc (script,
style sheet, icon) from this server (``/docs-assets/...``: the files the ``fastapi-offline``
package ships, MIT) instead of FastAPI's default CDN, so the API docs work in an offline lab.
(``swagger-ui-bundle`` ships Swagger UI 4, which cannot read FastAPI's OpenAPI 3.1.)

:func:`install_offline_docs` replaces FastAPI's two doc routes in place (same position in the
route table, so a later catch-all mount of the web UI cannot shadow them). Without the package
the default CDN pages stay and a warning is logged.
"""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable
from pathlib import Path

from fastapi import FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from starlette.routing import Mount

log = logging.getLogger(__name__)

ASSETS_PATH = "/docs-assets"


def assets_dir() -> Path | None:
    """The folder with ``swagger-ui-bundle.js``, ``swagger-ui.css``, ``redoc.standalone.js`` and
    ``favicon.png``, or None without the package."""
    try:
        import fastapi_offline
    except ImportError:
        return None
    folder = Path(fastapi_offline.__file__).parent / "static"
    return folder if (folder / "swagger-ui-bundle.js").is_file() else None


def _replace_route(app: FastAPI, path: str,
                   endpoint: Callable[[], Awaitable[HTMLResponse]]) -> bool:
    routes = app.router.routes
    index = next((i for i, r in enumerate(routes)
                  if not isinstance(r, Mount) and getattr(r, "path", None) == path), None)
    if index is None:
        return False
    routes.pop(index)
    app.add_api_route(path, endpoint, include_in_schema=False, methods=["GET"])
    routes.insert(index, routes.pop())  # back where FastAPI's own route was
    return True


def install_offline_docs(app: FastAPI) -> bool:
    """Serve ``/docs`` (and ``/redoc``) with local assets; True when installed."""
    folder = assets_dir()
    if folder is None:
        log.warning("fastapi-offline is not installed: /docs loads Swagger UI from a CDN")
        return False
    openapi_url = app.openapi_url
    if openapi_url is None:
        return False
    title = f"{app.title} - API docs"
    oauth_url = app.swagger_ui_oauth2_redirect_url
    favicon = f"{ASSETS_PATH}/favicon.png"

    async def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=openapi_url, title=title, oauth2_redirect_url=oauth_url,
            swagger_js_url=f"{ASSETS_PATH}/swagger-ui-bundle.js",
            swagger_css_url=f"{ASSETS_PATH}/swagger-ui.css", swagger_favicon_url=favicon,
            swagger_ui_parameters=app.swagger_ui_parameters)

    async def redoc() -> HTMLResponse:
        return get_redoc_html(openapi_url=openapi_url, title=title,
                              redoc_js_url=f"{ASSETS_PATH}/redoc.standalone.js",
                              redoc_favicon_url=favicon, with_google_fonts=False)

    done = False
    if app.docs_url is not None:
        done = _replace_route(app, app.docs_url, swagger_ui)
    if app.redoc_url is not None:
        done = _replace_route(app, app.redoc_url, redoc) or done
    if done:
        app.router.routes.insert(0, Mount(ASSETS_PATH, app=StaticFiles(directory=str(folder)),
                                          name="docs-assets"))
    return done
