"""The OCU page and the experimenter console under the server's real Content-Security-Policy
(issue 10 item 13), the page's protocol-version check (item 12) and an observer's STOP
(item 4), in headless Chromium.

The other browser tests bypass the CSP (Playwright's ``wait_for_function`` evaluates strings,
which the CSP forbids); here nothing is bypassed: the page must join, draw its map (data:/blob:
images), frame the robot-camera view from another port and be framed by the console, with no
CSP violation. Waiting is done by polling ``page.evaluate`` (a DevTools call, not page script).
"""

from __future__ import annotations

import asyncio
import json
import threading
import time
from collections.abc import Callable
from typing import Any

from browser_fixture import INIT_SCRIPT, VIEWPORT, require_module
from server_fixture import LiveServer, run

from ocu_server.client import OcuClient

CSP_SPY = """
window.__csp = [];
document.addEventListener("securitypolicyviolation",
  (e) => window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`));
"""


def _poll(page: Any, expr: str, timeout: float = 20.0) -> Any:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = page.evaluate(expr)
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {expr}")


def _page(browser: Any, errors: list[str]) -> Any:
    ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1)  # the real CSP
    ctx.add_init_script(INIT_SCRIPT)
    ctx.add_init_script(CSP_SPY)
    page = ctx.new_page()
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.on("console", lambda m: errors.append(m.text) if m.type == "error"
            and "Content Security Policy" in m.text else None)
    return page


def test_browser_ocu_page_and_console_work_under_the_csp(browser: Any,
                                                         ocu_server: LiveServer) -> None:
    require_module("viser", "robot camera view")
    errors: list[str] = []
    sid = ocu_server.create_session(arena="training", mode="mi")
    page = _page(browser, errors)
    try:
        page.goto(f"{ocu_server.url}/?session={sid}")
        _poll(page, f"document.getElementById('start-session').value === {sid!r}")
        page.click("#join-btn")
        _poll(page, "window.__ocu.state !== null && window.__ocu.hello !== null", 30.0)
        # the map (a PNG from the hello, decoded through data:/blob: images) is drawn
        _poll(page, "window.__ocu.map && window.__ocu.map.map !== null", 10.0)
        # the camera iframe (viser, another port) is allowed by frame-src
        _poll(page, "document.getElementById('camera').src.startsWith('http')", 30.0)
        service = ocu_server.app.state.camera
        end = time.monotonic() + 60
        while time.monotonic() < end and service.clients(sid) < 1:
            time.sleep(0.1)
        assert service.clients(sid) >= 1, "the camera iframe never connected under the CSP"
        # the console frames the OCU page (X-Frame-Options SAMEORIGIN, frame-ancestors 'self')
        page.goto(f"{ocu_server.url}/experimenter.html")
        token = ocu_server.app.state.experiment.token
        page.fill("#token", token)
        page.click("#login-btn")
        page.wait_for_selector("#console:not([hidden])", timeout=10000)
        page.evaluate(f"""() => {{ const f = document.createElement("iframe");
            f.id = "csp-probe"; f.src = "/?session={sid}&role=observer";
            document.body.appendChild(f); }}""")
        _poll(page, "(() => { const d = document.getElementById('csp-probe').contentDocument;"
                    " return d && d.getElementById('join-btn') !== null; })()", 15.0)
        assert page.evaluate("window.__csp") == []
        assert errors == [], errors
    finally:
        page.context.close()
        if ocu_server.app.state.camera is not None:
            ocu_server.app.state.camera.close(sid)
        ocu_server.delete_session(sid)


def test_browser_page_refuses_another_major_protocol_version(browser: Any,
                                                             ocu_server: LiveServer) -> None:
    """The page gets a hello of protocol 2 (rewritten in flight) and refuses it clearly."""
    errors: list[str] = []
    sid = ocu_server.create_session(arena="training", mode="mi")
    page = _page(browser, errors)

    def rewrite(ws: Any) -> None:
        server = ws.connect_to_server()

        def from_server(message: str | bytes) -> None:
            if isinstance(message, str) and message.startswith('{"type":"hello"'):
                m = json.loads(message)
                m["protocol"] = 2
                message = json.dumps(m)
            ws.send(message)

        on: Callable[..., Any] = server.on_message
        on(from_server)

    try:
        page.route_web_socket("**/ws/sessions/**", rewrite)
        page.goto(f"{ocu_server.url}/?session={sid}")
        _poll(page, f"document.getElementById('start-session').value === {sid!r}")
        page.click("#join-btn")
        _poll(page, "document.getElementById('conn-text').textContent"
                    ".includes('incompatible server')", 15.0)
        text = page.locator(".toast", has_text="Incompatible server").first.text_content()
        assert text is not None and "protocol 2" in text and "protocol 1" in text
        assert page.evaluate("window.__ocu.hello") is None
    finally:
        page.context.close()
        ocu_server.delete_session(sid)


def test_browser_observer_presses_stop_and_is_told_the_driver_left(
        browser: Any, ocu_server: LiveServer) -> None:
    """Issue 10 item 4 on the page: an observer's STOP button stops the robot (and latches);
    when the driver leaves, the observer is told so it can take over."""
    errors: list[str] = []
    sid = ocu_server.create_session(arena="training", mode="hi")
    page = _page(browser, errors)
    page.route("**/api/sessions/*/camera", lambda r: r.fulfill(
        status=200, content_type="application/json", body='{"enabled": false}'))

    async def driver() -> None:
        async with await OcuClient.connect(ocu_server.url, sid) as c:
            await c.loa("teleoperation")
            await c.wait_for(lambda m: getattr(m, "type", "") == "loa_changed", 5.0)
            while ocu_server.app.state.manager.get(sid).trial.loa.value != "stop":
                await asyncio.sleep(0.05)

    try:
        page.goto(f"{ocu_server.url}/?session={sid}")
        _poll(page, f"document.getElementById('start-session').value === {sid!r}")
        page.check("#start-observer")
        page.click("#join-btn")
        _poll(page, "window.__ocu.hello !== null && window.__ocu.role === 'observer'", 30.0)
        th = threading.Thread(target=lambda: run(driver(), timeout=60.0))
        th.start()
        _poll(page, "window.__ocu.state && window.__ocu.state.loa === 'teleoperation'", 20.0)
        page.click("#btn-stop")
        th.join(60.0)
        assert ocu_server.app.state.manager.get(sid).trial.mux.stop_latched
        page.locator(".toast", has_text="The driver left").first.wait_for(timeout=10000)
        assert errors == [], errors
    finally:
        page.context.close()
        ocu_server.delete_session(sid)
