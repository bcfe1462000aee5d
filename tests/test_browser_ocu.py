"""The browser OCU in real headless Chromium (Playwright): map, teleop, goals, LOA, alerts,
camera. Every check reads the server's truth (REST / the in-process session) or canvas pixels.

Screenshots of the main states go to ``test-artifacts/`` (with OCU_UPDATE_SCREENSHOT=1 one is
copied to docs/screenshot.png).
"""

from __future__ import annotations

import math
import os
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from browser_fixture import ARTIFACTS, OcuPage, require_module, second_page

from ocu_server.tasks.prompts import attach_task_content

Factory = Callable[..., OcuPage]
DOCS_SCREENSHOT = Path(__file__).resolve().parent.parent / "docs" / "screenshot.png"

# Pixel classes of the map canvas (see web/js/mapview.js COLORS and the ROS map colours).
COUNT_PIXELS = """
(() => {
  const c = document.getElementById("map");
  const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let black = 0, red = 0, green = 0, white = 0;
  for (let i = 0; i < d.length; i += 4) {
    const r = d[i], g = d[i + 1], b = d[i + 2];
    if (r < 30 && g < 30 && b < 30) black++;
    else if (r > 200 && g < 80 && b < 80) red++;
    else if (g > 150 && r < 80 && b < 130) green++;
    else if (r > 240 && g > 240 && b > 240) white++;
  }
  return { black, red, green, white };
})()
"""


def _speed(s: dict[str, Any]) -> float:
    return abs(float(s["velocity"]["v"]))


def _moved(a: dict[str, Any], b: dict[str, Any]) -> float:
    return math.hypot(b["pose"]["x"] - a["pose"]["x"], b["pose"]["y"] - a["pose"]["y"])


def _teleop_mode_page(ocu_factory: Factory) -> tuple[OcuPage, dict[str, Any]]:
    o = ocu_factory(arena="training", mode="teleop")
    s0 = o.wait_state(lambda s: s["loa"] == "teleoperation", what="teleoperation LOA")
    o.page.locator("#map").focus()
    return o, s0


def test_browser_page_loads_without_console_errors(ocu_factory: Factory) -> None:
    o = ocu_factory(join=False)
    o.page.wait_for_selector("#start-session option", state="attached")
    o.screenshot("ocu_start")
    o.page.click("#join-btn")
    o.wait_js("window.__ocu.state !== null")
    o.wait_js("document.getElementById('conn').dataset.state === 'open'")
    o.wait_js("document.getElementById('latency').textContent.endsWith(' ms')"
              " && !document.getElementById('latency').textContent.startsWith('—')")
    assert o.page.locator("#role-text").text_content() == "driver"
    assert o.page.locator("#loa-value").text_content().strip() != "—"
    o.page.wait_for_timeout(500)
    o.screenshot("ocu_console")
    assert o.console_errors == []


def test_browser_map_shows_wall_and_laser_colours(ocu_factory: Factory) -> None:
    o = ocu_factory()
    o.wait_js("window.__ocu.map.map !== null && window.__ocu.map.scan && "
              "window.__ocu.map.scan.n > 50")
    o.page.wait_for_timeout(200)  # a frame or two of requestAnimationFrame
    px = o.page.evaluate(COUNT_PIXELS)
    assert px["black"] > 500, px   # walls
    assert px["white"] > 5000, px  # free space
    assert px["red"] > 50, px      # laser returns
    # Each laser return is drawn where the wall is: the world -> screen transform agrees with
    # the map's (a return's screen pixel lies within a few px of a black wall pixel).
    near = o.page.evaluate("""
(() => {
  const m = window.__ocu.map, c = document.getElementById("map");
  const off = m.map.img.getContext("2d");
  let ok = 0, n = 0;
  for (let i = 0; i < m.scan.n; i += 7) {
    const x = m.scan.pts[2 * i], y = m.scan.pts[2 * i + 1];
    const col = Math.floor((x - m.map.x0) / m.map.w * m.map.img.width);
    const row = Math.floor((m.map.y0 + m.map.h - y) / m.map.h * m.map.img.height);
    const d = off.getImageData(col - 2, row - 2, 5, 5).data;
    let wall = false;
    for (let k = 0; k < d.length; k += 4) if (d[k] < 30) wall = true;
    n++; if (wall) ok++;
  }
  return [ok, n];
})()""")
    assert near[1] > 5 and near[0] >= 0.9 * near[1], near


def test_browser_arrow_up_drives_and_release_stops(ocu_factory: Factory) -> None:
    o, s0 = _teleop_mode_page(ocu_factory)
    # the server's own tick record (sim time, commanded and true speed): how fast the robot
    # stops once the release has arrived, whatever the wall-clock lag of a loaded machine
    ticks: list[tuple[float, float, float]] = []
    o.session().tick_listeners.append(
        lambda st, _ev: ticks.append((st.t, st.cmd.v, abs(st.velocity.v))))
    o.page.keyboard.down("ArrowUp")
    moving = o.wait_state(lambda s: s["velocity"]["v"] > 0.15, what="robot moving forward")
    o.page.keyboard.up("ArrowUp")
    stopped = o.wait_state(lambda s: _speed(s) < 1e-3 and s["cmd"]["v"] == 0.0,
                           what="robot stopped after key-up")
    rec = list(ticks)
    i_drive = max(i for i, (_, cmd, _v) in enumerate(rec) if cmd > 0.0)
    t_release = rec[i_drive + 1][0]  # first tick commanded 0 after the last forward one
    t_stop = next(t for t, cmd, v in rec[i_drive + 1:] if v < 1e-3)
    assert t_stop - t_release <= 0.6 + 1e-6, (t_release, t_stop)
    assert _moved(s0, moving) > 0.01
    # Reaching 0.15 m/s at 0.5 m/s^2 and braking at 1 m/s^2 covers at least 0.034 m.
    assert _moved(s0, stopped) > 0.03
    # Forward means along the heading (the training start faces +y).
    assert stopped["pose"]["y"] > s0["pose"]["y"] + 0.03
    # It stays stopped: no command leaks after the release.
    o.page.wait_for_timeout(400)
    later = o.rest_state()
    assert _speed(later) < 1e-3
    assert _moved(stopped, later) < 1e-3


def test_browser_blur_stops_robot(ocu_factory: Factory) -> None:
    o, _ = _teleop_mode_page(ocu_factory)
    o.page.keyboard.down("ArrowUp")
    o.wait_state(lambda s: s["velocity"]["v"] > 0.15, what="robot moving forward")
    o.page.evaluate("window.dispatchEvent(new Event('blur'))")
    stopped = o.wait_state(lambda s: _speed(s) < 1e-3 and s["cmd"]["v"] == 0.0,
                           what="robot stopped after window blur")
    assert o.page.evaluate("window.__ocu.teleop.held.size") == 0
    o.page.wait_for_timeout(400)
    assert _moved(stopped, o.rest_state()) < 1e-3
    o.page.keyboard.up("ArrowUp")


def test_browser_click_drag_sets_goal_with_heading_and_path(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_js("window.__ocu.map.map !== null")
    gx, gy = 2.4, 7.0  # waypoint B of the training arena
    heading = math.radians(135.0)
    box = o.page.locator("#map").bounding_box()
    sx, sy = o.page.evaluate(f"window.__ocu.map.toScreen({gx}, {gy})")
    x0, y0 = box["x"] + sx, box["y"] + sy
    length = 80.0
    x1, y1 = x0 + length * math.cos(heading), y0 - length * math.sin(heading)
    o.page.mouse.move(x0, y0)
    o.page.mouse.down()
    o.page.mouse.move((x0 + x1) / 2, (y0 + y1) / 2, steps=4)
    o.page.mouse.move(x1, y1, steps=4)
    o.screenshot("ocu_goal_drag")
    o.page.mouse.up()
    scale = o.page.evaluate("window.__ocu.map.view.scale")  # px per m
    s = o.wait_state(lambda s: s["goal"] is not None and len(s["path"]["points"]) >= 2,
                     what="goal and global path")
    assert abs(s["goal"]["x"] - gx) < 2.0 / scale and abs(s["goal"]["y"] - gy) < 2.0 / scale
    assert abs(math.remainder(s["goal"]["theta"] - heading, 2 * math.pi)) < 0.03
    assert s["goal_status"] == "active"
    o.wait_js("document.getElementById('st-goal').textContent === 'active'")
    o.wait_js("window.__ocu.map.path.length >= 2")
    o.page.wait_for_timeout(200)
    px = o.page.evaluate(COUNT_PIXELS)
    assert px["green"] > 40, px  # the path is drawn
    o.screenshot("ocu_goal_path")


def _press_pad(o: OcuPage, button: int) -> None:
    o.page.evaluate(f"window.__pad.buttons[{button}].pressed = true; "
                    f"window.__pad.buttons[{button}].value = 1")
    o.page.wait_for_timeout(150)  # at least two 20 Hz polls
    o.page.evaluate(f"window.__pad.buttons[{button}].pressed = false; "
                    f"window.__pad.buttons[{button}].value = 0")
    o.page.wait_for_timeout(100)


def test_browser_gamepad_buttons_switch_loa_and_alert(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_state(lambda s: s["loa"] == "teleoperation", what="teleoperation at start")
    o.page.evaluate("window.__ocu.conn.send({type: 'goal', x: 2.4, y: 7.0, theta: 1.57})")
    o.wait_state(lambda s: s["goal_status"] == "active", what="goal active")
    tones_before = len(o.page.evaluate("window.__audio.tones"))
    _press_pad(o, 0)  # A = autonomy
    o.wait_state(lambda s: s["loa"] == "autonomy", what="LOA autonomy after gamepad A")
    # The alert: a banner naming the LOA and the initiator, the tone, then speech.
    banner = o.page.locator("#loa-banner[data-loa=autonomy]")
    banner.wait_for(timeout=5000)
    text = banner.text_content() or ""
    assert "AUTONOMY" in text and "operator" in text
    assert o.page.locator("#loa-value").text_content() == "autonomy"
    o.wait_js("window.__speech.some((u) => u.text === 'autonomy')", timeout=5)
    tones = o.page.evaluate("window.__audio.tones")
    assert len(tones) > tones_before
    speech_t = o.page.evaluate("window.__speech.find((u) => u.text === 'autonomy').t")
    assert speech_t - tones[-1] >= 1000.0  # speech comes ~1.2 s after the tone
    o.screenshot("ocu_loa_alert")
    _press_pad(o, 3)  # Y = teleoperation
    o.wait_state(lambda s: s["loa"] == "teleoperation", what="LOA teleoperation after Y")
    o.wait_js("window.__speech.some((u) => u.text === 'teleoperation')", timeout=5)
    _press_pad(o, 4)  # LB = stop
    o.wait_state(lambda s: s["loa"] == "stop", what="LOA stop after LB")
    o.wait_js("window.__speech.some((u) => u.text === 'stopped')", timeout=5)
    o.wait_js("document.getElementById('loa-value').textContent === 'STOPPED'")
    assert o.page.locator("#loa-indicator").get_attribute("data-loa") == "stop"


def test_browser_gamepad_stick_drives(ocu_factory: Factory) -> None:
    o, s0 = _teleop_mode_page(ocu_factory)
    o.page.evaluate("window.__pad.axes[1] = 0.1")  # inside the deadzone: nothing
    o.page.wait_for_timeout(300)
    assert _speed(o.rest_state()) < 1e-3
    o.page.evaluate("window.__pad.axes[1] = -1.0")  # stick forward
    o.wait_state(lambda s: s["velocity"]["v"] > 0.15, what="moving with the stick")
    o.page.evaluate("window.__pad.axes[1] = 0.0")
    stopped = o.wait_state(lambda s: _speed(s) < 1e-3, what="stopped when the stick is released")
    assert stopped["pose"]["y"] > s0["pose"]["y"] + 0.03  # >= 0.034 m, see above


@pytest.mark.parametrize("cards", [False, True], ids=["generic", "card_series"])
def test_browser_task_prompt_answer(ocu_factory: Factory, cards: bool) -> None:
    o = ocu_factory(arena="training", mode="hi")
    session = o.session()
    trial = session.trial
    original_step = trial.step

    def step_then_trigger(inp: Any) -> Any:
        # The experimenter's trigger, made inside the tick: Trial.step starts a fresh event
        # list, so an event emitted between two ticks would not be published.
        events = original_step(inp)
        trial.step = original_step
        if cards:
            attach_task_content(trial)  # the mental-rotation series of the experiments layer
        else:
            trial.tasks.content = None  # a prompt without items (a TaskManager without content)
        trial.trigger_task("mental_rotation")
        return events

    session._task.get_loop().call_soon_threadsafe(setattr, trial, "step", step_then_trigger)
    o.page.locator("#task:not([hidden])").wait_for(timeout=10000)
    o.screenshot("ocu_task_cards" if cards else "ocu_task")
    prompt = o.page.evaluate("window.__ocu.task.current")
    series = (prompt.get("content") or {}).get("cards")
    assert bool(series) == cards
    clicks = len(series) if series else 1
    for _ in range(clicks):  # a card series is answered card by card
        o.page.locator("#task-choices button", has_text="same").click()
    end = time.monotonic() + 10
    while time.monotonic() < end and trial.tasks.history[-1].t_end is None:
        time.sleep(0.05)
    done = trial.tasks.history[-1]
    assert done.id == prompt["id"] and done.t_end is not None
    assert len(done.answers) == clicks
    assert all(a.get("answer", a.get("response")) == "same" for a in done.answers)
    assert o.page.locator("#task").is_hidden()


def test_browser_observer_take_over(ocu_factory: Factory, browser: Any) -> None:
    o = ocu_factory(arena="training", mode="teleop")
    o.wait_js("document.getElementById('role-text').textContent === 'driver'")
    with second_page(browser, o, query="") as p2:
        p2.wait_for_function(f"document.getElementById('start-session').value === "
                             f"{o.session_id!r}")
        p2.click("#join-btn")
        # the page says "observer" before it is connected (index.html's default): wait for the
        # server's hello, so this checks a take-over on an open socket (the reconnecting case
        # is the next test)
        p2.wait_for_function("window.__ocu.hello !== null && window.__ocu.role === 'observer'",
                             timeout=30000)
        p2.wait_for_function("document.getElementById('role-text').textContent === 'observer'")
        p2.click("#takeover-btn")
        p2.wait_for_function("document.getElementById('role-text').textContent === 'driver'")
        o.wait_js("document.getElementById('role-text').textContent === 'observer'")


def test_browser_take_over_clicked_while_reconnecting_is_applied(ocu_factory: Factory,
                                                                  browser: Any) -> None:
    """A take-over clicked while the observer's socket is down is sent when it is back (it
    used to be dropped silently)."""
    o = ocu_factory(arena="training", mode="teleop")
    o.wait_js("document.getElementById('role-text').textContent === 'driver'")
    with second_page(browser, o) as p2:
        p2.wait_for_function("window.__ocu.hello !== null && window.__ocu.role === 'observer'",
                             timeout=30000)
        # Hold the observer's reconnection: refuse new sockets until the click is made.
        p2.evaluate("window.__ocu.conn.backoff = 3000")
        session = o.session()

        def drop_observers() -> None:
            for c in list(session.clients.values()):
                if c.id != session.driver:
                    c.close_after_flush(1012, "restart")

        session._task.get_loop().call_soon_threadsafe(drop_observers)
        p2.wait_for_function("document.getElementById('conn').dataset.state === 'reconnecting'")
        p2.click("#takeover-btn")
        p2.locator(".toast", has_text="Taking over when connected").wait_for(timeout=5000)
        p2.wait_for_function("document.getElementById('role-text').textContent === 'driver'",
                             timeout=30000)
        o.wait_js("document.getElementById('role-text').textContent === 'observer'")


def test_browser_session_closed_is_shown_and_not_retried(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_js("document.getElementById('conn').dataset.state === 'open'")
    o.server.delete_session(o.session_id)
    o.wait_js("document.getElementById('conn-text').textContent.includes('session closed')")
    assert o.page.locator("#conn").get_attribute("data-state") == "closed"
    o.page.locator(".toast", has_text="Session ended").first.wait_for(timeout=5000)


def test_browser_camera_iframe_connects(ocu_factory: Factory) -> None:
    require_module("viser", "robot camera view")
    o = ocu_factory(arena="usar_office", mode="autonomy", camera=True)
    # Drive to office B meanwhile, ending up facing its victim (for the screenshot).
    o.page.evaluate("window.__ocu.conn.send({type: 'goal', x: 2.6, y: 4.3, theta: 0.656})")
    o.wait_js("document.getElementById('camera').src.startsWith('http')", timeout=30)
    service = o.server.app.state.camera
    end = time.monotonic() + 60
    while time.monotonic() < end and service.clients(o.session_id) < 1:
        time.sleep(0.1)
    assert service.clients(o.session_id) >= 1, "the camera iframe never connected to viser"
    src = o.page.evaluate("document.getElementById('camera').src")
    assert f":{service.port_for(o.session_id)}/" in src
    # A click into the camera view must not keep the keyboard focus there.
    o.page.locator("#camera").click(position={"x": 60, "y": 40})
    o.wait_js("document.activeElement !== document.getElementById('camera')", timeout=5)
    o.page.locator("#map").focus()
    # Hide viser's "software WebGL" notice (shown by headless Chromium only) in the screenshot.
    cam_frame = next(f for f in o.page.frames if f.url.startswith(src.split("?")[0]))
    cam_frame.evaluate("""() => { const s = document.createElement("style");
        s.textContent = ".mantine-Notifications-root { display: none !important; }";
        document.head.appendChild(s); }""")
    o.wait_state(lambda s: s["goal_status"] == "succeeded", timeout=40, what="arrival in B")
    o.page.wait_for_timeout(2000)  # the software renderer draws the view of the victim
    shot = o.screenshot("ocu_camera")
    if os.environ.get("OCU_UPDATE_SCREENSHOT"):  # refresh the README picture on request only
        shutil.copyfile(shot, DOCS_SCREENSHOT)
    assert (ARTIFACTS / "ocu_camera.png").stat().st_size > 10_000
