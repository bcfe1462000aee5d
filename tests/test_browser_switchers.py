"""The OCU shows the switcher plugins (real server, real Chromium): NEMICS negotiation tiles
with the shrinking deadline bar and keyboard answers; the BOIR intent drawn on the map; the
operator-state chip fed by the browser's own focus/visibility messages."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from browser_fixture import OcuPage

Factory = Callable[..., OcuPage]


def _goal_ahead(o: OcuPage) -> None:
    """A goal 2.5 m straight ahead of the start (usar_office: down the free corridor)."""
    o.page.evaluate("""(() => {
      const s = window.__ocu.hello.arena.start;
      window.__ocu.conn.send({type: "goal", x: s.x + 2.5 * Math.cos(s.theta),
                              y: s.y + 2.5 * Math.sin(s.theta), theta: s.theta});
    })()""")


def test_browser_negotiation_tiles_and_accept_by_keyboard(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="usar_office", mode="mi", switcher="nemics")
    o.page.locator("#map").focus()
    _goal_ahead(o)
    # The idle operator with a goal: EMICS's error reaches 0.1, the robot offers autonomy.
    o.wait_state(lambda s: (s.get("negotiation") or {}).get("ai_offer") == "autonomy",
                 timeout=30.0, what="an AI offer")
    o.wait_js("document.querySelector('.neg-tile[data-loa=\"autonomy\"]').dataset.state === 'ai'")
    assert not o.page.locator("#negotiation").is_hidden()
    w1 = o.page.evaluate("parseFloat(document.getElementById('neg-bar-fill').style.width)")
    o.page.wait_for_timeout(700)
    w2 = o.page.evaluate("parseFloat(document.getElementById('neg-bar-fill').style.width)")
    assert 0.0 < w2 < w1 <= 100.0  # the deadline bar shrinks
    o.screenshot("ocu_negotiation_offer")
    o.page.keyboard.press("Enter")  # accept
    s = o.wait_state(lambda s: s["loa"] == "autonomy", timeout=10.0, what="accepted autonomy")
    assert s["negotiation"]["agreed"] == "autonomy"
    o.wait_js("document.querySelector('.neg-tile[data-loa=\"autonomy\"]').dataset.state"
              " === 'agreed'")
    assert o.console_errors == []


def test_browser_intent_drawn_and_operator_state_sent(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="usar_office", mode="mi", switcher="hier")
    s: dict[str, Any] = o.wait_state(lambda s: bool(s.get("intent")), timeout=20.0,
                                     what="intent in the state")
    names = [g["name"] for g in s["intent"]["goals"]]
    o.wait_js("window.__ocu.intent.intent && window.__ocu.intent.intent.goals.length === "
              f"{len(names)}")
    o.page.wait_for_timeout(300)
    teal = o.page.evaluate("""(() => {
      const c = document.getElementById("map");
      const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
      let n = 0;
      for (let i = 0; i < d.length; i += 4) {
        const near = (a, b) => Math.abs(a - b) < 12;
        if (near(d[i], 20) && near(d[i + 1], 184) && near(d[i + 2], 166)) n++;
      }
      return n; })()""")
    assert teal > 50  # the intent discs and labels
    # The page is focused and visible: the browser reports the OCU focus, the chip shows it.
    o.wait_state(lambda s: (s.get("operator_state") or {}).get("source") == "browser",
                 timeout=10.0, what="browser operator-state samples")
    o.wait_js("document.getElementById('st-opstate').textContent.includes('available')")
    o.screenshot("ocu_intent")
    assert o.console_errors == []


def test_browser_shared_control_is_its_own_loa(ocu_factory: Factory) -> None:
    o = ocu_factory(arena="usar_office", mode="hi", switcher="none")
    o.page.locator("#map").focus()
    o.page.keyboard.press("Digit4")
    o.wait_state(lambda s: s["loa"] == "shared", what="shared control")
    o.wait_js("document.getElementById('loa-indicator').dataset.loa === 'shared'")
    o.wait_js("window.__ocu.alerts.log.some((a) => a.loa === 'shared')")
    color = o.page.evaluate(
        "getComputedStyle(document.querySelector('#loa-indicator .loa-value')).color")
    assert color == "rgb(94, 234, 212)"  # the shared-control colour, not teleop's or autonomy's
    o.page.keyboard.down("KeyW")
    s = o.wait_state(lambda s: s["cmd"]["v"] > 0.1, what="driving in shared control")
    o.page.keyboard.up("KeyW")
    o.wait_state(lambda s: s["cmd"]["v"] == 0.0 and s["cmd"]["w"] == 0.0, what="released: zero")
    assert s["loa"] == "shared" and o.console_errors == []


def test_browser_start_screen_creates_a_session_with_a_switcher(ocu_factory: Factory) -> None:
    o = ocu_factory(join=False)
    o.page.wait_for_selector("#start-arena option", state="attached")
    o.page.select_option("#start-arena", "usar_office")
    o.page.select_option("#start-switcher", "hier")
    o.page.click("#create-btn")
    o.wait_js("window.__ocu.hello !== null && window.__ocu.hello.switcher === 'hier'")
    assert "HierEMICS" in (o.page.locator("#why .panel-title").text_content() or "")
    created = o.page.evaluate("window.__ocu.sessionId")
    assert created != o.session_id
    assert o.console_errors == []
    o.server.delete_session(created)  # the session runs in real time: do not leave it behind
