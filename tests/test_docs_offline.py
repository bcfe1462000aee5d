"""``/docs`` works without the internet: Swagger UI's assets come from the server itself."""

from __future__ import annotations

import re
from typing import Any

import httpx
import pytest
from server_fixture import LiveServer


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_docs_pages_use_only_same_origin_assets(ocu_server: LiveServer, page: str) -> None:
    html = httpx.get(ocu_server.url + page, timeout=30).text
    urls = re.findall(r"""(?:src|href|url)\s*[:=]\s*['"]([^'"]+)['"]""", html)
    assert len(urls) >= 2, html
    assert all(u.startswith("/") for u in urls), urls  # no CDN
    for u in urls:
        r = httpx.get(ocu_server.url + u, timeout=30)
        assert r.status_code == 200, u


def test_docs_render_offline_in_chromium(browser: Any, ocu_server: LiveServer) -> None:
    ctx = browser.new_context()
    foreign: list[str] = []

    def offline(route: Any) -> None:  # the lab has no internet: anything else fails
        if route.request.url.startswith(ocu_server.url):
            route.continue_()
        else:
            foreign.append(route.request.url)
            route.abort("internetdisconnected")

    try:
        page = ctx.new_page()
        page.route("**/*", offline)
        page.goto(ocu_server.url + "/docs")
        page.wait_for_selector(".swagger-ui .info .title", timeout=30000)
        assert "ocu-sim OCU server" in page.text_content(".swagger-ui .info .title")
        page.wait_for_selector(".opblock-summary-path", timeout=30000)  # operations listed
        assert foreign == []
    finally:
        ctx.close()
