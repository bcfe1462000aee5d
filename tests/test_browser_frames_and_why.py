"""Browser-test plumbing and the why panel: waiting for an iframe that attaches late (the cause
of a flaky console test), failure reports naming the Chromium really used, and the why panel
explaining a standing robot under EMICS."""

from __future__ import annotations

from typing import Any

from browser_fixture import CHROMIUM, OcuPage, wait_for_frame

LATE_IFRAME = """<!DOCTYPE html><html><body><script>
setTimeout(() => { const f = document.createElement('iframe');
  f.src = '/child?role=observer'; document.body.appendChild(f); }, 400);
</script></body></html>"""


def test_wait_for_frame_waits_for_a_late_iframe(browser: Any) -> None:
    ctx = browser.new_context()
    try:
        page = ctx.new_page()
        page.route("http://frames.test/", lambda r: r.fulfill(
            status=200, content_type="text/html", body=LATE_IFRAME))
        page.route("http://frames.test/child*", lambda r: r.fulfill(
            status=200, content_type="text/html",
            body="<script>window.ready = true</script>"))
        page.goto("http://frames.test/")
        # the old lookup, next(f for f in page.frames if ...), raises StopIteration here
        assert not any("role=observer" in f.url for f in page.frames)
        frame = wait_for_frame(page, "role=observer", timeout_s=10)
        assert "role=observer" in frame.url
        frame.wait_for_function("window.ready === true", timeout=10000)
        assert wait_for_frame(page, "role=observer") == frame  # already there: no wait
    finally:
        ctx.close()


def test_browser_repr_names_the_system_chromium(browser: Any) -> None:
    text = repr(browser)
    assert "ms-playwright" not in text
    assert str(CHROMIUM) in text or "chromium" in text


def test_why_panel_says_the_expert_rotates_in_place(ocu_factory: Any) -> None:
    # training: the start faces away from the first leg's plan, so the expert turns on the spot
    o: OcuPage = ocu_factory(arena="training", mode="mi")
    o.page.evaluate("window.__ocu.conn.send({type: 'goal', x: 2.4, y: 7.0, theta: 1.57})")
    o.wait_js("document.getElementById('why-reason').textContent"
              ".includes('expert rotating in place: error 0')", timeout=20)
    s = o.rest_state()
    assert s["loa"] == "teleoperation" and abs(s["velocity"]["v"]) < 1e-3
