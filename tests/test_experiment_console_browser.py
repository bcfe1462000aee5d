"""The experimenter console and the participant's NASA-TLX in real headless Chromium: token
login, registering a participant, starting the trial in the assigned order, watching it; the
participant's OCU drives it to the end, gets the TLX dialog (six 0..100 sliders in steps of 5)
and its answer lands in the store."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from browser_fixture import (
    ARTIFACTS,
    INIT_SCRIPT,
    VIEWPORT,
    camera_off_route,
    wait_for_frame,
)
from server_fixture import LiveServer, test_settings

from ocu_server.experiment.store import Store

TOKEN = "console-token-0123456789"
STUDY: dict[str, Any] = {
    "name": "console_pilot", "arena": "training", "localisation": "truth",
    "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                   {"name": "MI", "mode": "mi", "switcher": "fuzzy"}],
    # 400 s simulated at time_scale 10 = 40 s of wall time: the typing test needs the trial
    # still running after the observer frame's start-up, which took > 9 s (the old 90 s limit)
    # on a loaded machine; the driven trial ends at its goal well before.
    "training": None, "trial_time_limit_s": 400,
}


@pytest.fixture(scope="module")
def exp_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    db = tmp_path_factory.mktemp("console") / "study.sqlite3"
    srv = LiveServer(test_settings(db=db, experimenter_token=TOKEN, default_session=None,
                                   time_scale=10.0, camera=False))
    srv.start()
    r = httpx.post(srv.url + "/api/experiment/studies", json=STUDY,
                   headers={"Authorization": f"Bearer {TOKEN}"}, timeout=30.0)
    r.raise_for_status()
    try:
        yield srv
    finally:
        srv.stop()


def _page(browser: Any, errors: list[str]) -> Any:
    # bypass_csp: Playwright's wait_for_function evaluates strings (eval), which the server's
    # CSP forbids; tests/test_browser_csp.py checks the pages under the real CSP.
    ctx = browser.new_context(viewport=VIEWPORT, device_scale_factor=1, bypass_csp=True)
    ctx.add_init_script(INIT_SCRIPT)
    page = ctx.new_page()
    page.on("pageerror", lambda exc: errors.append(f"pageerror: {exc}"))
    page.route("**/api/sessions/*/camera", camera_off_route)
    return page


def test_experiment_console_and_tlx_in_the_browser(browser: Any, exp_server: LiveServer) -> None:
    errors: list[str] = []
    ARTIFACTS.mkdir(exist_ok=True)
    page = _page(browser, errors)
    page.goto(f"{exp_server.url}/experimenter.html")
    page.fill("#token", "not-the-token")
    page.click("#login-btn")
    page.wait_for_function("document.getElementById('login-error').textContent.includes("
                           "'wrong token')", timeout=10000)
    page.fill("#token", TOKEN)
    page.click("#login-btn")
    page.wait_for_selector("#console:not([hidden])", timeout=10000)
    assert page.evaluate("sessionStorage.getItem('ocu-sim.experimenter-token')") == TOKEN
    page.fill("#code", "P01")
    page.click("#register-btn")
    row = page.wait_for_selector("tr[data-code=P01]", timeout=10000)
    assert "HI: planned" in row.text_content() and "MI: planned" in row.text_content()
    page.fill("#code", "P01")  # twice -> a clear error, nothing added
    page.click("#register-btn")
    page.wait_for_function("document.getElementById('console-error').textContent"
                           ".includes('participant_exists')", timeout=10000)
    assert page.locator("tr[data-code]").count() == 1

    # a reload keeps the token (sessionStorage): straight into the console
    page.reload()
    page.wait_for_selector("#console:not([hidden])", timeout=10000)
    page.click("tr[data-code=P01] [data-action=start]")
    page.wait_for_selector("#live-panel:not([hidden])", timeout=15000)
    sid = page.evaluate("window.__console.liveSession")
    tid = page.evaluate("window.__console.liveTrial")
    assert page.locator("#watch").get_attribute("src").endswith("role=observer")
    watch = wait_for_frame(page, "role=observer")  # the iframe may not have attached yet
    watch.wait_for_function("window.__ocu && window.__ocu.hello !== null", timeout=30000)
    assert watch.evaluate("window.__ocu.role") == "observer"
    page.screenshot(path=str(ARTIFACTS / "experiment-console.png"))
    page.click("[data-mark=task_start]")
    page.wait_for_function("document.getElementById('log').textContent.includes("
                           "'mark task_start')", timeout=10000)

    # the participant's OCU (the console's link) drives the trial to its end
    ocu = _page(browser, errors)
    ocu.goto(exp_server.url + page.locator("#ocu-link").get_attribute("href"))
    ocu.wait_for_function("window.__ocu.hello !== null && window.__ocu.role === 'driver'",
                          timeout=30000)
    ocu.evaluate("""() => { const o = window.__ocu, wp = o.hello.arena.waypoints.B;
        o.conn.send({type: 'loa', loa: 'autonomy'});
        o.conn.send({type: 'goal', x: wp.x, y: wp.y, theta: wp.theta}); }""")
    ocu.wait_for_selector("#tlx .tlx-scale", timeout=60000)
    assert ocu.locator("#tlx input[type=range]").count() == 6
    first = ocu.locator("#tlx input[type=range]").first
    assert (first.get_attribute("min"), first.get_attribute("max"),
            first.get_attribute("step")) == ("0", "100", "5")
    assert "Perfect" in ocu.locator("#tlx [data-scale=performance]").text_content()
    assert ocu.locator("#tlx button[type=submit]").is_disabled()  # nothing rated yet
    values = {"mental": "60", "physical": "5", "temporal": "35", "performance": "20",
              "effort": "50", "frustration": "10"}
    for name, v in values.items():
        ocu.locator(f"#tlx input[name={name}]").fill(v)
    ocu.screenshot(path=str(ARTIFACTS / "experiment-tlx.png"))
    ocu.click("#tlx button[type=submit]")
    ocu.wait_for_function("document.body.textContent.includes('Your answers were saved')",
                          timeout=10000)
    page.wait_for_selector("#live-panel", state="hidden", timeout=15000)  # console noticed

    store = Store(exp_server.settings.db, recover=False)
    try:
        tr = store.get_trial(tid)
        assert tr.status == "completed" and tr.condition == "HI"
        log = store.load_log(tid)
        assert log.questionnaires["tlx"]["raw"] == pytest.approx(180 / 6)
        assert [e.get("label") for e in log.events if e["type"] == "mark"] == [
            "trial_start", "task_start", "trial_end"]
    finally:
        store.close()
    assert sid == f"trial-{tid}"
    assert errors == []


def test_console_takes_typing_during_a_live_trial(browser: Any, exp_server: LiveServer) -> None:
    """The watch frame (an observer OCU) never pulls the keyboard focus from the console; an
    aborted trial shows "retry pending", not "done"; the log numbers are not clipped."""
    errors: list[str] = []
    page = _page(browser, errors)
    page.on("dialog", lambda d: d.accept())
    page.goto(f"{exp_server.url}/experimenter.html")
    page.fill("#token", TOKEN)
    page.click("#login-btn")
    page.wait_for_selector("#console:not([hidden])", timeout=10000)
    page.fill("#code", "P02")
    page.click("#register-btn")
    page.wait_for_selector("tr[data-code=P02]", timeout=10000)
    page.click("tr[data-code=P02] [data-action=start]")
    page.wait_for_selector("#live-panel:not([hidden])", timeout=15000)
    page.wait_for_function("document.getElementById('watch').src.includes('role=observer')")
    watch = None
    for _ in range(100):
        watch = next((f for f in page.frames if "role=observer" in f.url), None)
        if watch is not None:
            break
        page.wait_for_timeout(100)
    assert watch is not None
    watch.wait_for_function("window.__ocu && window.__ocu.state !== null", timeout=30000)
    page.wait_for_timeout(500)  # the frame's start-up (join, first states) is over
    page.click("#note")
    page.keyboard.type("robot hesitates", delay=30)
    page.wait_for_timeout(300)
    assert page.input_value("#note") == "robot hesitates"
    assert page.evaluate("document.activeElement.id") == "note"
    # Typing in the console never reaches the embedded observer view: no "You are observing"
    # (a key it took would make it tell the observer). Other toasts, e.g. the watchdog's
    # "Server overloaded" on a loaded machine, are about the server, not the keys.
    toasts = watch.evaluate("window.__ocu.alerts.toastLog")
    assert not [t for t in toasts if "observ" in str(t).lower()], toasts
    page.click("#note-btn")
    page.wait_for_function("document.getElementById('log').textContent.includes("
                           "'note: robot hesitates')", timeout=10000)
    page.click("#code")
    page.keyboard.type("P03", delay=30)
    page.wait_for_timeout(300)
    assert page.input_value("#code") == "P03"
    page.click("#abort-btn")
    page.wait_for_selector("#live-panel", state="hidden", timeout=15000)
    page.wait_for_function("document.querySelector('tr[data-code=P02] [data-action=start]')"
                           ".dataset.state === 'retry'", timeout=10000)
    label = page.locator("tr[data-code=P02] [data-action=start]").text_content() or ""
    assert "retry pending" in label and "done" not in label
    # Twelve log lines: the marker "10." fits in the list's padding.
    for i in range(12):
        page.evaluate(f"document.getElementById('log').prepend(Object.assign("
                      f"document.createElement('li'), {{textContent: 'line {i}'}}))")
    fits = page.evaluate("""(() => {
        const log = document.getElementById('log');
        const probe = document.createElement('span');
        probe.textContent = '100. ';
        probe.style.font = getComputedStyle(log).font;
        document.body.append(probe);
        const w = probe.getBoundingClientRect().width;
        probe.remove();
        return parseFloat(getComputedStyle(log).paddingLeft) >= w; })()""")
    assert fits
    page.screenshot(path=str(ARTIFACTS / "experiment-console-typing.png"))
    assert errors == []
