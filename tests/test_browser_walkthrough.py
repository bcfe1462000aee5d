"""The operator walkthrough of issue 15 in real headless Chromium: goal feedback, alerts, layout
at several window sizes, accessibility, the RViz-like tools (2D Pose Estimate, layers), the
gamepad mapping check, the TLX form and the task panel. Every check reads the server's truth or
the page's DOM / canvas pixels; screenshots go to ``test-artifacts/``.
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from browser_fixture import OcuPage, require_module, second_page
from PIL import Image
from server_fixture import LiveServer

from ocu_server.tasks.tlx import tlx_form

Factory = Callable[..., OcuPage]
WALL = (3.2375, 3.5875)  # inside a wall of the training arena (m)
VIEWPORTS = [(390, 844), (800, 600), (1000, 700), (1600, 900), (1920, 1080)]


def _in_session(o: OcuPage, fn: Callable[[Any], Any]) -> None:
    """Run ``fn(trial)`` on the session's event loop inside a tick (events are published)."""
    session = o.session()
    trial = session.trial
    original = trial.step

    def step_then(inp: Any) -> Any:
        events = original(inp)
        trial.step = original
        fn(trial)
        return events

    session._task.get_loop().call_soon_threadsafe(setattr, trial, "step", step_then)


def _toasts(o: OcuPage) -> list[str]:
    log: list[str] = o.page.evaluate("window.__ocu.alerts.toastLog")
    return log


# ------------------------------------------------------------------------------ 5: goals
def test_each_goal_gets_exactly_one_outcome_toast(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.page.evaluate("window.__ocu.map.onGoal(99, 2, 0)")  # outside the map: refused
    o.page.locator(".toast", has_text="Outside the map").first.wait_for(timeout=5000)
    for _ in range(2):  # two unreachable goals in a row: two outcomes
        n = len([t for t in _toasts(o) if t == "Goal aborted"])
        o.page.evaluate(f"window.__ocu.map.onGoal({WALL[0]}, {WALL[1]}, 0)")
        o.wait_js(f"window.__ocu.alerts.toastLog.filter((t) => t === 'Goal aborted').length "
                  f"=== {n + 1}")
    o.page.wait_for_timeout(600)
    log = _toasts(o)
    assert "Goal sent" not in log
    assert log.count("Goal aborted") == 2 and log.count("Outside the map") == 1, log
    # Coalesced on screen into one card that says how often.
    card = o.page.locator(".toast", has_text="Goal aborted")
    assert card.count() == 1 and "×2" in (card.text_content() or "")
    # A reachable goal: one "succeeded", nothing else.
    o.page.evaluate("window.__ocu.conn.send({type: 'loa', loa: 'autonomy'});"
                    "window.__ocu.map.onGoal(0.8, 1.1, 1.5708)")
    o.wait_state(lambda s: s["goal_status"] == "succeeded", timeout=30, what="goal reached")
    o.page.locator(".toast", has_text="Goal succeeded").wait_for(timeout=5000)
    o.page.wait_for_timeout(500)
    assert _toasts(o).count("Goal succeeded") == 1


# ------------------------------------------------------------------------------ 6 + 10: alerts
def test_loa_change_banner_speech_cancel_and_one_announcement(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_state(lambda s: s["loa"] == "teleoperation", what="teleoperation")
    o.page.evaluate("window.__ocu.conn.send({type: 'goal', x: 2.4, y: 7.0, theta: 1.57})")
    o.wait_state(lambda s: s["goal_status"] == "active", what="goal active")
    o.page.locator("#map").focus()
    o.page.keyboard.press("Digit2")
    o.wait_state(lambda s: s["loa"] == "autonomy", what="autonomy")
    o.page.keyboard.press("Space")  # STOP well within the 1.2 s speech delay
    o.wait_state(lambda s: s["loa"] == "stop", what="stop")
    o.wait_js("window.__speech.some((u) => u.text === 'stopped')", timeout=5)
    o.page.wait_for_timeout(800)
    spoken = [u["text"] for u in o.page.evaluate("window.__speech")]
    assert "autonomy" not in spoken, spoken  # replaced before it was spoken: dropped
    banner = o.page.locator("#loa-banner")
    assert banner.is_visible() and banner.get_attribute("data-loa") == "stop"
    text = banner.text_content() or ""
    assert "STOPPED" in text and "operator" in text
    assert o.page.locator(".toast[data-loa]").count() == 0  # an LOA change is not a toast
    colour = o.page.evaluate("getComputedStyle(document.getElementById('loa-banner'))"
                             ".backgroundColor")
    assert colour == "rgb(229, 72, 77)"  # --stop
    o.screenshot("walkthrough_loa_banner")
    # Exactly one live region carries the LOA change (no role=alert nested in aria-live).
    regions = o.page.evaluate("""[...document.querySelectorAll(
        '[aria-live], [role=alert], [role=status], [role=log]')]
        .filter((e) => e.getAttribute('aria-live') !== 'off' && !e.closest('[hidden]'))
        .filter((e) => /stopped/i.test(e.textContent)).map((e) => e.id || e.className)""")
    assert regions == ["sr-alert"], regions


def test_toasts_coalesce_and_keep_clear_of_waypoints(ocu_factory: Factory,
                                                     browser: Any) -> None:
    o = ocu_factory(arena="training", mode="teleop")
    o.wait_js("document.getElementById('role-text').textContent === 'driver'")
    with second_page(browser, o) as p2:
        p2.wait_for_function("window.__ocu.hello !== null")
        p2.click("#takeover-btn")
        o.page.locator(".toast", has_text="Another operator took over").wait_for(timeout=5000)
        o.page.locator("#map").focus()
        for _ in range(4):
            o.page.keyboard.press("Digit1")
            o.page.wait_for_timeout(60)
        o.wait_js("window.__ocu.alerts.toastLog.filter((t) => t === 'You are observing')"
                  ".length === 4")
        observing = o.page.locator(".toast", has_text="You are observing")
        assert observing.count() == 1 and "×4" in (observing.text_content() or "")
        assert o.page.locator(".toast", has_text="Another operator took over").count() == 1
        o.screenshot("walkthrough_toasts")
        # No toast covers a waypoint of the map.
        box = o.page.locator("#toasts").bounding_box()
        canvas = o.page.locator("#map").bounding_box()
        pts = o.page.evaluate("Object.values(window.__ocu.hello.arena.waypoints)"
                              ".map((w) => window.__ocu.map.toScreen(w.x, w.y))")
        for sx, sy in pts:
            x, y = canvas["x"] + sx, canvas["y"] + sy
            inside = (box["x"] - 12 <= x <= box["x"] + box["width"] + 12
                      and box["y"] - 12 <= y <= box["y"] + box["height"] + 12)
            assert not inside, (x, y, box)
        # ... nor the map's top-left quarter.
        assert box["x"] > canvas["x"] + canvas["width"] / 2 or \
            box["y"] > canvas["y"] + canvas["height"] / 2, box


def test_connection_changes_are_announced(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_js("document.getElementById('sr-status').textContent.includes('connected')")
    session = o.session()

    def drop() -> None:
        for c in list(session.clients.values()):
            c.close_after_flush(1012, "restart")

    session._task.get_loop().call_soon_threadsafe(drop)
    o.wait_js("document.getElementById('sr-status').textContent.includes('reconnecting')")
    o.wait_js("document.getElementById('sr-status').textContent === 'Connection: connected'")


# ------------------------------------------------------------------------------ 7: layout
def _visible_unobscured(o: OcuPage, selector: str) -> bool:
    result: bool = o.page.evaluate("""(sel) => {
        const el = document.querySelector(sel);
        const r = el.getBoundingClientRect();
        if (r.width < 1 || r.top < 0 || r.left < 0 || r.bottom > innerHeight
            || r.right > innerWidth) return false;
        const hit = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
        return hit === el || el.contains(hit);
    }""", selector)
    return result


def test_stop_and_loa_visible_at_every_size_and_map_does_not_jump(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="mi")
    o.wait_js("window.__ocu.map.map !== null")
    # An active goal: the why panel shows its memberships and rules (its full height).
    o.page.evaluate("window.__ocu.conn.send({type: 'goal', x: 2.4, y: 7.0, theta: 1.57})")
    o.wait_js("document.querySelectorAll('#why-rules li').length >= 3", timeout=15)
    for w, h in VIEWPORTS:
        o.page.set_viewport_size({"width": w, "height": h})
        o.page.wait_for_timeout(250)
        o.screenshot(f"walkthrough_layout_{w}x{h}")
        for sel in ("#btn-stop", "#loa-value"):
            assert _visible_unobscured(o, sel), f"{sel} not visible at {w}x{h}"
        if w >= 1600:  # the why panel's explanation is above the fold on desktops
            bottom = o.page.evaluate("document.getElementById('why-reason')"
                                     ".getBoundingClientRect().bottom")
            assert bottom <= h, (w, h, bottom)
    o.page.set_viewport_size({"width": 1600, "height": 900})
    o.page.wait_for_timeout(250)
    # The pose-estimate outline is visible on white free space.
    o.page.evaluate("window.__ocu.map.view.scale = 120; window.__ocu.map.setFollow(true)")
    o.page.wait_for_timeout(200)
    n = o.page.evaluate("""(() => {
        const c = document.getElementById('map');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        for (let i = 0; i < d.length; i += 4)
          if (d[i] < 40 && d[i + 1] > 90 && d[i + 1] < 150 && d[i + 2] > 120 && d[i + 2] < 180) n++;
        return n; })()""")
    assert n > 30, n
    o.page.evaluate("window.__ocu.map.setFollow(false); window.__ocu.map.fit()")
    o.page.wait_for_timeout(200)
    before = o.page.evaluate("window.__ocu.map.toScreen(2.4, 7.0)")
    _in_session(o, lambda trial: trial.trigger_task("mental_rotation"))
    o.page.locator("#task:not([hidden])").wait_for(timeout=10000)
    o.page.wait_for_timeout(300)
    after = o.page.evaluate("window.__ocu.map.toScreen(2.4, 7.0)")
    assert math.hypot(after[0] - before[0], after[1] - before[1]) < 1.0, (before, after)
    # 4: a free session's region task carries its figures.
    assert o.page.locator("#task-figures").is_visible()
    assert "Card 1 of" in (o.page.locator("#task-question").text_content() or "")
    o.screenshot("walkthrough_task_open")
    # 9: the task panel closes when the trial ends.
    _in_session(o, lambda trial: trial._emit(trial.t, "trial_end", completed=False,
                                             reason="time limit"))
    o.page.locator("#task").wait_for(state="hidden", timeout=5000)


# ------------------------------------------------------------------------------ 10: keyboard goal
def test_keyboard_goal_cursor(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    s0 = o.wait_state(lambda s: s["loa"] == "teleoperation", what="teleoperation")
    o.page.locator("#map").focus()
    o.page.keyboard.press("Enter")
    for key, n in (("ArrowRight", 5), ("ArrowUp", 3), ("KeyR", 2)):
        for _ in range(n):
            o.page.keyboard.press(key)
    o.screenshot("walkthrough_keyboard_cursor")
    o.page.keyboard.press("Enter")
    s = o.wait_state(lambda s: s["goal"] is not None, what="keyboard goal")
    p0 = s0["pose"]
    assert s["goal"]["x"] == pytest.approx(p0["x"] + 0.5, abs=0.02)
    assert s["goal"]["y"] == pytest.approx(p0["y"] + 0.3, abs=0.02)
    assert math.remainder(s["goal"]["theta"] - (p0["theta"] + math.radians(30)),
                          2 * math.pi) == pytest.approx(0.0, abs=0.01)
    # The arrows moved the cursor, not the robot.
    assert math.hypot(s["pose"]["x"] - p0["x"], s["pose"]["y"] - p0["y"]) < 0.005


# ------------------------------------------------------------------------------ 11: pose estimate
def _drag(o: OcuPage, wx: float, wy: float, heading: float, length: float = 70.0) -> None:
    box = o.page.locator("#map").bounding_box()
    sx, sy = o.page.evaluate(f"window.__ocu.map.toScreen({wx}, {wy})")
    x0, y0 = box["x"] + sx, box["y"] + sy
    o.page.mouse.move(x0, y0)
    o.page.mouse.down()
    o.page.mouse.move(x0 + length * math.cos(heading) / 2, y0 - length * math.sin(heading) / 2,
                      steps=3)
    o.page.mouse.move(x0 + length * math.cos(heading), y0 - length * math.sin(heading), steps=3)
    o.page.mouse.up()


def test_pose_estimate_tool(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_js("window.__ocu.map.map !== null")
    o.page.locator("#map").focus()
    o.page.keyboard.press("KeyP")
    assert o.page.locator("#btn-pose").get_attribute("aria-pressed") == "true"
    _drag(o, 1.6, 2.0, 0.0)
    s = o.wait_state(lambda s: abs(s["pose_estimate"]["x"] - 1.6) < 0.35
                     and abs(s["pose_estimate"]["y"] - 2.0) < 0.35, what="pose estimate")
    assert abs(math.remainder(s["pose_estimate"]["theta"], 2 * math.pi)) < 0.4
    assert s["goal"] is None  # the drag set no goal
    assert o.page.locator("#btn-pose").get_attribute("aria-pressed") == "false"  # one shot
    logged = [e for e in o.session().trial.events if e.type == "pose_estimate"]
    assert len(logged) == 1 and logged[0].data["x"] == pytest.approx(1.6, abs=0.05)
    o.page.locator(".toast", has_text="Pose estimate set").wait_for(timeout=5000)


# ------------------------------------------------------------------------------ 12: layers
COUNT = """(() => {
  const c = document.getElementById('map');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  const n = { red: 0, costmap: 0, particle: 0 };
  for (let i = 0; i < d.length; i += 4) {
    const r = d[i], g = d[i + 1], b = d[i + 2];
    if (r > 200 && g < 80 && b < 80) n.red++;
    if ((r > 150 && g < 110 && b > 150) || (r < 110 && g > 150 && b > 150)) n.costmap++;
    if (r > 190 && g < 80 && b > 100 && b < 160) n.particle++;
  }
  return n; })()"""


def test_layers_toggle_stream_and_persist(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_js("window.__ocu.map.scan && window.__ocu.map.scan.n > 50")
    assert o.page.evaluate(COUNT)["red"] > 50  # the laser is on by default
    o.page.click("#btn-layers")
    for layer in ("costmap", "particles", "grid", "laser"):
        o.page.click(f"#layers-menu input[data-layer={layer}]")
    client = next(iter(o.session().clients.values()))
    end = time.monotonic() + 5
    while time.monotonic() < end and client.layers != {"costmap", "particles"}:
        time.sleep(0.05)
    assert client.layers == {"costmap", "particles"}
    # The robot's local costmap exists once its autonomy drives.
    o.page.evaluate("window.__ocu.conn.send({type: 'loa', loa: 'autonomy'});"
                    "window.__ocu.conn.send({type: 'goal', x: 0.8, y: 2.5, theta: 1.57})")
    o.wait_js("window.__ocu.map.costmap !== null && window.__ocu.map.particles.length > 10",
              timeout=20)
    o.page.evaluate("window.__ocu.map.view.scale = 110; window.__ocu.map.setFollow(true)")
    o.page.wait_for_timeout(300)
    n = o.page.evaluate(COUNT)
    assert n["red"] == 0, n  # laser hidden
    assert n["costmap"] > 200 and n["particle"] > 20, n
    o.screenshot("walkthrough_layers")
    o.page.reload()
    o.page.wait_for_function(f"document.getElementById('start-session').value === "
                             f"{o.session_id!r}", timeout=15000)
    o.page.click("#join-btn")
    o.wait_js("window.__ocu.hello !== null")
    checked = o.page.evaluate("Object.fromEntries([...document.querySelectorAll("
                              "'#layers-menu input')].map((b) => [b.dataset.layer, b.checked]))")
    assert checked == {"costmap": True, "plan": True, "laser": False, "grid": True,
                       "particles": True}
    o.wait_js("window.__ocu.map.costmap !== null", timeout=10)  # streamed again at once


# ------------------------------------------------------------------------------ 13: gamepad
def test_gamepad_without_standard_mapping_is_ignored(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.wait_state(lambda s: s["loa"] == "teleoperation", what="teleoperation")
    o.page.evaluate("window.__pad.mapping = ''; window.__pad.buttons[4].pressed = true;"
                    "window.__pad.axes[1] = -1")
    o.page.locator("#drive-hint[data-kind=gamepad]").wait_for(timeout=5000)
    assert "not supported" in (o.page.locator("#drive-hint").text_content() or "")
    o.page.wait_for_timeout(500)
    s = o.rest_state()
    assert s["loa"] == "teleoperation" and abs(s["velocity"]["v"]) < 1e-3
    o.page.evaluate("window.__pad.buttons[4].pressed = false; window.__pad.axes[1] = 0;"
                    "window.__pad.mapping = 'standard'")
    o.page.locator("#drive-hint").wait_for(state="hidden", timeout=5000)


# ------------------------------------------------------------------------------ 9: TLX
def _accent_pixels(png: bytes) -> int:
    px = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = px[..., 0], px[..., 1], px[..., 2]
    return int(((b > 180) & (r < 140) & (g > 120) & (g < 200)).sum())


@pytest.mark.parametrize("size", [(1000, 700), (800, 600)], ids=["1000x700", "800x600"])
def test_tlx_starts_unset_and_submit_is_reachable(ocu_factory: Factory,
                                                  size: tuple[int, int]) -> None:
    o = ocu_factory(arena="training", mode="hi")
    o.page.set_viewport_size({"width": size[0], "height": size[1]})
    prompt = {"kind": "tlx", "form": tlx_form(), "submit": "/nowhere", "token": "x"}
    o.page.evaluate(f"window.__ocu.tlx.show({json.dumps(prompt)})")
    slider = o.page.locator("#tlx input[name=mental]")
    assert _accent_pixels(slider.screenshot()) == 0  # no knob, no fill: not rated
    assert _visible_unobscured(o, "#tlx button[type=submit]")
    o.screenshot(f"walkthrough_tlx_{size[0]}x{size[1]}")
    slider.fill("70")
    o.page.wait_for_timeout(100)
    assert _accent_pixels(slider.screenshot()) > 10  # rated: the knob shows


# ------------------------------------------------------------------------------ camera (2, 3, 8)
async def _restart(server: LiveServer, sid: str) -> None:
    """Like a server restart for one page: its socket drops (1012), the session starts over
    under the same id (the robot back at its start) and the camera server is a new one."""
    manager = server.app.state.manager
    old = manager.sessions[sid]
    new = await manager.create(old.arena_name, old.mode, old.switcher, old.seed,
                               session_id=f"{sid}-next")
    cam = server.app.state.camera
    if cam is not None:
        await asyncio.to_thread(cam.close, sid)
    # Swap in one step (the page never sees the id missing), then drop the old clients.
    manager.sessions[sid] = manager.sessions.pop(f"{sid}-next")
    new.id = sid
    old.closed = True
    if old._task is not None:
        old._task.cancel()
    for c in list(old.clients.values()):
        c.close_after_flush(1012, "server restart")


def _camera_port(o: OcuPage) -> int:
    src = o.page.evaluate("document.getElementById('camera').src")
    return int(src.split(":")[2].split("/")[0])


@pytest.mark.slow  # two viser connections with software WebGL (~1 min)
def test_camera_reconnect_live_label_overlay_and_release(ocu_factory: Factory) -> None:
    require_module("viser", "robot camera view")
    o = ocu_factory(arena="training", mode="teleop", camera=True)
    service = o.server.app.state.camera
    o.page.evaluate("""(() => { window.__camLabels = [];
        new MutationObserver(() => window.__camLabels.push(
            document.getElementById('camera-state').textContent))
          .observe(document.getElementById('camera-state'), {childList: true,
                                                            characterData: true,
                                                            subtree: true}); })()""")
    o.wait_js("document.getElementById('camera-state').textContent === 'live'", timeout=60)
    port1 = _camera_port(o)
    assert port1 == service.port_if_running(o.session_id)
    # 8: the overlay names the LOA, speed and heading, over viser's own control corner.
    assert o.page.locator("#hud-loa").text_content() == "teleoperation"
    assert o.page.locator("#hud-heading").text_content() == "90°"
    hud = o.page.locator("#camera-hud").bounding_box()
    cam = o.page.locator("#camera-box").bounding_box()
    assert hud["x"] + hud["width"] >= cam["x"] + cam["width"] - 1
    assert hud["y"] + hud["height"] >= cam["y"] + cam["height"] - 1
    o.page.wait_for_timeout(3000)  # the software renderer draws the first view
    o.screenshot("walkthrough_camera")
    # Drive a little: a trail.
    o.page.locator("#map").focus()
    o.page.keyboard.down("ArrowUp")
    o.wait_state(lambda s: s["pose"]["y"] > 0.9, what="driven 0.3 m")
    o.page.keyboard.up("ArrowUp")
    assert o.page.evaluate("window.__ocu.map.trail.length") > 4
    # 3: a server restart: new session state, new camera server, the page reconnects.
    o.page.evaluate("window.__camLabels = []")
    o.server.call(_restart(o.server, o.session_id))
    o.wait_js("document.getElementById('conn').dataset.state === 'open'", timeout=20)
    o.wait_js("window.__ocu.state && window.__ocu.state.pose.y < 0.7", timeout=10)
    assert o.page.evaluate("window.__ocu.map.trail.length") <= 2  # not joined to the old one
    o.wait_js("document.getElementById('camera-state').textContent === 'live'", timeout=60)
    labels = o.page.evaluate("window.__camLabels")
    assert any(x != "live" for x in labels), labels  # not LIVE while the view was down
    assert _camera_port(o) == service.port_if_running(o.session_id)
    # 2: the view is released once its last viewer leaves. The viewer leaves the way an
    # operator does, by leaving the page: only removing the iframe's src left the page's
    # camera poll running, which (by design) asks for a new view within 2 s of the release,
    # so a 0.2 s check could miss the released moment.
    old = service.config
    service.config = old.model_copy(update={"idle_release_s": 1.0})
    try:
        o.page.goto("about:blank")
        # Up to 60 s: a viewer's websocket that the browser drops without a close frame is
        # only noticed by viser's keepalive (websockets' 20 s ping + 20 s pong timeout).
        end = time.monotonic() + 60
        while time.monotonic() < end and service.running(o.session_id):
            time.sleep(0.2)
        assert not service.running(o.session_id), (
            f"the unwatched view was not released ({service.clients(o.session_id)} viser "
            "client(s) still connected)")
    finally:
        service.config = old
