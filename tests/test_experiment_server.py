"""A small study driven through the REAL server: the experimenter's REST API (token) starts each
trial of a participant in the counterbalanced order as a live session, a scripted OcuClient
drives it (goals in autonomy), answers the secondary task and the TLX prompt; the store ends
with the right rows and metrics. Bad requests get clear errors and write nothing."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from ocu_server.api.protocol import ErrorMessage, StateMessage, TaskPromptMessage
from ocu_server.client import OcuClient
from ocu_server.experiment.store import Store
from ocu_server.experiment.study import assign_order
from ocu_server.tasks.mental_rotation import card_truth
from tests.server_fixture import LiveServer, run, test_settings

TOKEN = "test-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
TLX = {"ratings": {"mental": 55, "physical": 10, "temporal": 40, "performance": 25,
                   "effort": 50, "frustration": 20}}
STUDY: dict[str, Any] = {
    "name": "live_pilot", "arena": "training", "localisation": "truth",
    "design": "latin_square",
    "conditions": [{"name": "HI", "mode": "hi", "switcher": "none"},
                   {"name": "MI", "mode": "mi", "switcher": "fuzzy"}],
    "training": {"arena": "training", "mode": "hi", "time_limit_s": 90, "max_collisions": 5},
    "trial_time_limit_s": 90,
}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    db = tmp_path_factory.mktemp("exp") / "study.sqlite3"
    srv = LiveServer(test_settings(db=db, experimenter_token=TOKEN, default_session=None,
                                   time_scale=10.0, camera=False))
    srv.start()
    try:
        yield srv
    finally:
        srv.stop()


def _http(server: LiveServer) -> httpx.Client:
    return httpx.Client(base_url=server.url, timeout=30.0, headers=AUTH)


async def _drive(server: LiveServer, session: str) -> dict[str, Any]:
    """Drive one trial to its end (autonomy to each waypoint), answer the task cards and
    return the TLX prompt."""
    async with await OcuClient.connect(server.url, session) as c:
        assert c.role == "driver"
        arena = c.hello.arena
        await c.loa("autonomy")
        sent_for: int | None = None
        since = 0
        while True:
            m = await c.next_message(timeout=60.0)
            if isinstance(m, TaskPromptMessage):
                p = m.prompt
                if p.get("kind") == "tlx":
                    return p
                for i, card in enumerate(p["content"]["cards"]):
                    await c.task_answer({"id": p["id"], "item": i,
                                         "response": card_truth(card)})
            elif isinstance(m, StateMessage) and not m.completed:
                since += 1
                if m.loa != "autonomy" and since % 20 == 0:
                    await c.loa("autonomy")
                if sent_for != m.route_index or (m.goal_status != "active" and since % 40 == 0):
                    sent_for = m.route_index
                    wp = arena.waypoints[arena.route[min(m.route_index, len(arena.route) - 1)]]
                    await c.goal(wp.x, wp.y, wp.theta)
            elif isinstance(m, ErrorMessage) and m.code not in ("loa_refused", "clamped"):
                raise AssertionError(f"unexpected error {m.code}: {m.message}")


async def _late_tlx(server: LiveServer, session: str) -> dict[str, Any]:
    """The TLX prompt as a client that joins after the trial ended gets it."""
    async with await OcuClient.connect(server.url, session) as c:
        m = await c.wait_for(lambda m: isinstance(m, TaskPromptMessage), timeout=20.0)
        assert isinstance(m, TaskPromptMessage)
        return m.prompt


def test_experiment_api_needs_the_token(server: LiveServer) -> None:
    with httpx.Client(base_url=server.url, timeout=30.0) as h:
        assert h.get("/api/experiment/studies").status_code == 401
        r = h.get("/api/experiment/studies", headers={"Authorization": "Bearer wrong-token"})
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        r = h.post("/api/experiment/studies", json=STUDY, headers={"Authorization": "Basic x"})
        assert r.status_code == 401
        assert h.post("/api/experiment/trials/1/tlx", json=TLX).status_code == 401


def test_full_study_through_the_server(server: LiveServer, tmp_path: Path) -> None:
    with _http(server) as h:
        r = h.post("/api/experiment/studies", json=STUDY)
        assert r.status_code == 201, r.text
        assert h.post("/api/experiment/studies", json=STUDY).json()["code"] == "study_exists"
        bad = h.post("/api/experiment/studies/live_pilot/participants", json={"code": "Jo Doe"})
        assert bad.status_code == 422 and bad.json()["code"] == "bad_participant_code"
        assert h.post("/api/experiment/studies/live_pilot/participants",
                      json={"code": "P00"}).status_code == 201
        r = h.post("/api/experiment/studies/live_pilot/participants", json={"code": "P01"})
        assert r.status_code == 201
        part = r.json()
        order = [STUDY["conditions"][i]["name"] for i in assign_order("latin_square", 1, 2)]
        assert [t["condition"] for t in part["trials"]] == ["training", *order]
        ids = [t["id"] for t in part["trials"]]

        # out of order: the 2nd condition before training -> 409, nothing written
        r = h.post("/api/experiment/studies/live_pilot/participants/P01/start",
                   json={"trial_id": ids[2]})
        assert r.status_code == 409 and r.json()["code"] == "out_of_order"
        r = h.post("/api/experiment/studies/live_pilot/participants/P09/start")
        assert r.status_code == 404 and r.json()["code"] == "unknown_participant"

        ran: list[str] = []
        tlx_scores: list[float] = []
        while True:
            nxt = h.get("/api/experiment/studies/live_pilot/participants/P01").json()
            if nxt["next_trial"] is None:
                break
            r = h.post("/api/experiment/studies/live_pilot/participants/P01/start")
            assert r.status_code == 201, r.text
            started = r.json()
            tid, sid = started["trial"]["id"], started["session"]
            assert started["trial"]["status"] == "running"
            assert started["watch"] == f"/?session={sid}&role=observer"
            # a second trial for the same participant at once -> 409, nothing written
            if tid != ids[-1]:
                r2 = h.post("/api/experiment/studies/live_pilot/participants/P01/start",
                            json={"trial_id": ids[-1], "force": True})
                assert r2.status_code == 409 and r2.json()["code"] == "trial_running"
            st = h.get("/api/experiment/studies/live_pilot").json()
            assert st["live"] == {str(tid): sid}
            assert h.post(f"/api/experiment/trials/{tid}/mark",
                          json={"label": "note", "note": "hello"}).status_code == 204
            assert h.post(f"/api/experiment/trials/{tid}/trigger",
                          json={"kind": "noise", "duration_s": 1.0}).status_code == 200
            # the TLX before the trial ended is refused
            r3 = h.post(f"/api/experiment/trials/{tid}/tlx", json=TLX)
            assert r3.status_code == 409 and r3.json()["code"] == "bad_status"

            prompt = run(_drive(server, sid), timeout=90.0)
            assert prompt["trial_id"] == tid and len(prompt["form"]["scales"]) == 6
            assert run(_late_tlx(server, sid), timeout=30.0) == prompt  # a late joiner too
            # malformed TLX (participant's one-time token): 422, nothing stored
            ptok = {"Authorization": f"Bearer {prompt['token']}"}
            bad_tlx = dict(TLX, ratings=dict(TLX["ratings"], mental=57))
            r4 = httpx.post(server.url + prompt["submit"], json=bad_tlx, headers=ptok)
            assert r4.status_code == 422 and r4.json()["code"] == "bad_tlx"
            r5 = httpx.post(server.url + prompt["submit"],
                            json={"ratings": dict(TLX["ratings"], effort=105)}, headers=ptok)
            assert r5.status_code == 422
            # the one-time token is for this trial only
            if ran:
                assert httpx.post(server.url + f"/api/experiment/trials/{ids[0]}/tlx", json=TLX,
                                  headers=ptok).status_code == 401
            r6 = httpx.post(server.url + prompt["submit"], json=TLX, headers=ptok)
            assert r6.status_code == 201, r6.text
            tlx_scores.append(r6.json()["raw"])
            assert h.post(prompt["submit"], json=TLX).json()["code"] == "bad_tlx"  # once only
            ran.append(started["trial"]["condition"])

        assert ran == ["training", *order]
        assert tlx_scores == [pytest.approx(200 / 6)] * 3
        metrics = h.get(f"/api/experiment/trials/{ids[1]}/metrics")
        assert metrics.status_code == 200
        m = metrics.json()
        assert m["tlx_raw"] == pytest.approx(200 / 6)
        assert m["task_count"] == 1 and m["task_missed"] == 0
        final = h.get("/api/experiment/studies/live_pilot").json()
        assert final["live"] == {}
        p01 = next(p for p in final["participants"] if p["code"] == "P01")
        assert [t["status"] for t in p01["trials"]] == ["completed"] * 3
        assert p01["trials"][0]["passed"] is True

    store = Store(server.settings.db, recover=False)
    try:
        for tid in ids:
            counts = store.counts(tid)
            tr = store.get_trial(tid)
            assert tr.status == "completed" and tr.end_reason == "route completed"
            assert counts["questionnaires"] == 1
            assert counts["samples"] == pytest.approx((tr.sim_time_s or 0) * 20, abs=2)
            assert counts["task_items"] == 10 and counts["task_answers"] == 10
            log = store.load_log(tid)
            labels = [e.get("label") for e in log.events if e["type"] == "mark"]
            assert labels == ["trial_start", "note", "noise_triggered", "trial_end"]
            assert all(a["correct"] for a in log.task_answers)
        assert [t.status for t in store.list_trials("live_pilot", "P00")] == ["planned"] * 3
    finally:
        store.close()


def test_abort_and_retry(server: LiveServer) -> None:
    study = dict(STUDY, name="abort_pilot", training=None)
    with _http(server) as h:
        assert h.post("/api/experiment/studies", json=study).status_code == 201
        h.post("/api/experiment/studies/abort_pilot/participants", json={"code": "Q1"})
        started = h.post("/api/experiment/studies/abort_pilot/participants/Q1/start").json()
        tid, sid = started["trial"]["id"], started["session"]
        r = h.post(f"/api/experiment/trials/{tid}/trigger", json={"kind": "task"})
        assert r.status_code == 200 and r.json()["prompt_id"] is not None
        r = h.post(f"/api/experiment/trials/{tid}/trigger", json={"kind": "task"})
        assert r.status_code == 409 and "still open" in r.json()["message"]
        r = h.post(f"/api/experiment/trials/{tid}/abort", json={"reason": "participant left"})
        assert r.status_code == 200 and r.json()["status"] == "aborted"
        assert sid not in [s["id"] for s in h.get("/api/sessions").json()]
        r = h.post(f"/api/experiment/trials/{tid}/mark", json={"label": "task_end"})
        assert r.status_code == 409 and r.json()["code"] == "bad_status"
        assert h.post(f"/api/experiment/trials/{tid}/retry").json()["attempt"] == 2
