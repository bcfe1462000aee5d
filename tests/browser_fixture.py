"""Playwright fixtures for the browser OCU tests: a real server (with the camera endpoint), the
system Chromium (``/usr/bin/chromium``, never a downloaded browser) and an OCU page joined to a
fresh session, with audio, speech and gamepads stubbed so tests can observe them.

Without Chromium (or the ``playwright`` package) the tests skip with a one-line reason, except
under ``CI=true`` where that is a failure: CI must never pass without running them.
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import pytest
from server_fixture import LiveServer, test_settings

from ocu_server.api.camera import close_camera, install_camera

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync"]
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
VIEWPORT = {"width": 1600, "height": 900}

# Stubs installed before any page script: a recording AudioContext, speechSynthesis and one
# standard-mapping gamepad whose axes/buttons the tests set through ``window.__pad``.
INIT_SCRIPT = """
(() => {
  window.__audio = { contexts: 0, tones: [] };
  window.__speech = [];
  class FakeAudioContext {
    constructor() { window.__audio.contexts++; this.state = "running"; this.destination = {}; }
    get currentTime() { return performance.now() / 1000; }
    resume() { return Promise.resolve(); }
    createGain() {
      const p = { setValueAtTime() {}, exponentialRampToValueAtTime() {},
                  linearRampToValueAtTime() {} };
      return { gain: p, connect() {} };
    }
    createOscillator() {
      window.__audio.tones.push(performance.now());
      return { type: "", frequency: { setValueAtTime() {} }, connect() {}, start() {}, stop() {} };
    }
  }
  window.AudioContext = FakeAudioContext;
  window.webkitAudioContext = FakeAudioContext;
  if (!window.SpeechSynthesisUtterance) {
    window.SpeechSynthesisUtterance = class { constructor(text) { this.text = text; } };
  }
  Object.defineProperty(window, "speechSynthesis", { configurable: true, value: {
    speak(u) { window.__speech.push({ text: u.text, t: performance.now() }); },
    cancel() {}, getVoices() { return []; },
  }});
  const buttons = Array.from({ length: 17 }, () => ({ pressed: false, touched: false, value: 0 }));
  window.__pad = { index: 0, id: "stub pad (STANDARD GAMEPAD)", connected: true,
                   mapping: "standard", axes: [0, 0, 0, 0], buttons, timestamp: 0 };
  Object.defineProperty(navigator, "getGamepads", { configurable: true,
                                                    value: () => [window.__pad] });
})();
"""


def browser_missing_reason() -> str | None:
    """Why the browser tests cannot run here, or None when they can."""
    if not CHROMIUM.exists() and shutil.which("chromium") is None:
        return "Chromium not installed at /usr/bin/chromium (run scripts/install-browser.sh)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the 'playwright' Python package is not installed (pip install playwright)"
    return None


def require_module(name: str, purpose: str) -> None:
    """Skip (fail under ``CI=true``) when an optional package is not installed."""
    try:
        __import__(name)
    except ImportError:
        reason = f"the optional '{name}' package is not installed ({purpose})"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"cannot run under CI=true: {reason}", pytrace=False)
        pytest.skip(reason)


def _require_browser() -> None:
    reason = browser_missing_reason()
    if reason is None:
        return
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"browser tests cannot run under CI=true: {reason}", pytrace=False)
    pytest.skip(reason)


class SystemBrowser:
    """The launched Playwright ``Browser`` (every attribute is its), whose repr names the
    executable really running: Playwright's own repr shows the bundled
    ``~/.cache/ms-playwright/...`` path of a browser that is never used, and pytest prints
    that repr in failure reports."""

    def __init__(self, browser: Any, executable: str) -> None:
        self._browser = browser
        self.executable = executable

    def __getattr__(self, name: str) -> Any:
        return getattr(self._browser, name)

    def __repr__(self) -> str:
        return f"<Browser chromium {self._browser.version} executable={self.executable}>"


@pytest.fixture(scope="session")
def browser() -> Iterator[Any]:
    """The system Chromium, headless, through Playwright (one per test session)."""
    _require_browser()
    from playwright.sync_api import sync_playwright

    pw = sync_playwright().start()
    exe = str(CHROMIUM) if CHROMIUM.exists() else str(shutil.which("chromium"))
    b = pw.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS, headless=True)
    try:
        yield SystemBrowser(b, exe)
    finally:
        b.close()
        pw.stop()


def wait_for_frame(page: Any, url_part: str, timeout_s: float = 30.0) -> Any:
    """The page's frame whose URL contains ``url_part``, waiting (Playwright's
    ``framenavigated`` event) until an iframe has attached and navigated there. With the sync
    API no event is handled between the check and the wait, so none can be missed."""
    for frame in page.frames:
        if url_part in frame.url:
            return frame
    return page.wait_for_event("framenavigated", predicate=lambda f: url_part in f.url,
                               timeout=timeout_s * 1000)


@pytest.fixture(scope="session")
def ocu_server() -> Iterator[LiveServer]:
    """A real OCU server with the camera endpoint installed (cameras start on demand)."""
    _require_browser()
    server = LiveServer(test_settings(arena="training", mode="mi"))
    if getattr(server.app.state, "camera", None) is None:  # create_app normally installs it
        install_camera(server.app, enabled=True)
    server.start()
    try:
        yield server
    finally:
        close_camera(server.app)
        server.stop()


@dataclass
class OcuPage:
    """An OCU page joined to its own session, with helpers to read the server's truth."""

    page: Any
    server: LiveServer
    session_id: str
    console_errors: list[str] = field(default_factory=list)

    def rest_state(self) -> dict[str, Any]:
        """The session's latest state from ``GET /api/sessions/{id}`` (the server's truth)."""
        r = httpx.get(f"{self.server.url}/api/sessions/{self.session_id}", timeout=10.0)
        r.raise_for_status()
        state: dict[str, Any] = r.json()["state"]
        return state

    def wait_state(self, predicate: Callable[[dict[str, Any]], bool], timeout: float = 15.0,
                   what: str = "condition") -> dict[str, Any]:
        """Poll the REST state until ``predicate`` holds (wall-clock timeout, s)."""
        end = time.monotonic() + timeout
        last: dict[str, Any] = {}
        while time.monotonic() < end:
            last = self.rest_state()
            if last and predicate(last):
                return last
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}; last state: "
                             f"loa={last.get('loa')} v={last.get('velocity')} "
                             f"goal={last.get('goal')} status={last.get('goal_status')}")

    def wait_js(self, expr: str, timeout: float = 15.0) -> Any:
        """Wait until the page expression is truthy; returns its value."""
        handle = self.page.wait_for_function(expr, timeout=timeout * 1000)
        return handle.json_value()

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path))
        return path

    def session(self) -> Any:
        """The in-process ``Session`` object (for experimenter actions in tests)."""
        return self.server.app.state.manager.get(self.session_id)


def camera_off_route(route: Any) -> None:
    """Answer the camera endpoint with "disabled" (keeps software WebGL out of most tests)."""
    route.fulfill(status=200, content_type="application/json",
                  body='{"enabled": false, "reason": "camera off in this test"}')


@contextmanager
def second_page(browser: Any, ocu: OcuPage, query: str = "&join=1") -> Iterator[Any]:
    """Another operator's page on ``ocu``'s session (its own browser context, camera off):
    ``/?session=ID`` plus ``query`` (default: joined at once); the context closes on exit."""
    ctx = browser.new_context(viewport={"width": 1280, "height": 800}, bypass_csp=True)
    try:
        ctx.add_init_script(INIT_SCRIPT)
        page = ctx.new_page()
        page.route("**/api/sessions/*/camera", camera_off_route)
        page.goto(f"{ocu.server.url}/?session={ocu.session_id}{query}")
        yield page
    finally:
        ctx.close()


def open_ocu(browser: Any, server: LiveServer, *, arena: str = "training", mode: str = "mi",
             camera: bool = False, join: bool = True, switcher: str | None = None) -> OcuPage:
    """A new browser context and page on a new session; joined unless ``join`` is False."""
    body: dict[str, Any] = {"arena": arena, "mode": mode}
    if switcher is not None:
        body["switcher"] = switcher
    sid = server.create_session(**body)
    # bypass_csp: Playwright's wait_for_function evaluates strings (eval), which the server's
    # CSP forbids; tests/test_browser_csp.py checks the pages under the real CSP.
    ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1, bypass_csp=True)
    ctx.add_init_script(INIT_SCRIPT)
    page = ctx.new_page()
    ocu = OcuPage(page=page, server=server, session_id=sid)
    origin = server.url

    def on_console(msg: Any) -> None:
        url = (msg.location or {}).get("url", "") if hasattr(msg, "location") else ""
        if msg.type == "error" and (not url or url.startswith(origin)):
            ocu.console_errors.append(f"{msg.text} @ {url}")

    page.on("console", on_console)
    page.on("pageerror", lambda exc: ocu.console_errors.append(f"pageerror: {exc}"))
    if not camera:
        page.route("**/api/sessions/*/camera", camera_off_route)
    page.goto(f"{server.url}/?session={sid}")
    if join:
        page.wait_for_function(
            f"document.getElementById('start-session').value === {sid!r}", timeout=15000)
        page.click("#join-btn")
        page.wait_for_function("window.__ocu.state !== null && window.__ocu.hello !== null",
                               timeout=30000)
    return ocu


@pytest.fixture
def ocu_factory(browser: Any, ocu_server: LiveServer) -> Iterator[Callable[..., OcuPage]]:
    """``ocu_factory(arena=..., mode=..., camera=...)`` opens pages; all closed afterwards."""
    opened: list[OcuPage] = []

    def make(**kw: Any) -> OcuPage:
        o = open_ocu(browser, ocu_server, **kw)
        opened.append(o)
        return o

    yield make
    errors: list[str] = []
    for o in opened:
        try:
            o.page.keyboard.up("ArrowUp")
            o.page.context.close()
        finally:
            if ocu_server.app.state.camera is not None:
                ocu_server.app.state.camera.close(o.session_id)
            ocu_server.delete_session(o.session_id)
        errors.extend(o.console_errors)
    assert errors == [], f"console errors on the OCU page: {errors}"
