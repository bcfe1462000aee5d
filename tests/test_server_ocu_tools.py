"""Server side of the OCU's RViz-like tools and goal feedback (issue 15): one outcome per goal
(goal ids), the driver-only 2D Pose Estimate (particle filter reset, logged), map layers
streamed only on request, task items in free sessions, camera views released when unwatched."""

from __future__ import annotations

import base64
import math
import time
from typing import Any

import numpy as np
import pytest
from server_fixture import LiveServer, run

from ocu_server.api.protocol import (
    ErrorMessage,
    EventMessage,
    GoalStatusMessage,
    LayersMessage,
    ServerMessage,
    StateMessage,
    TaskPromptMessage,
)
from ocu_server.arena import load_arena
from ocu_server.client import OcuClient
from ocu_server.geometry import Pose2D
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.types import OperatorInput

WALL = (3.2375, 3.5875)  # a cell inside a wall of the training arena (m)


def test_trial_repeated_aborts_of_new_goals_each_report() -> None:
    trial = Trial(load_arena("training"), TrialConfig(mode="hi"), seed=1)
    outcomes = []
    for _ in range(3):
        ev = trial.step(OperatorInput(goal=Pose2D(*WALL, 0.0)))
        outcomes += [e.data for e in ev if e.type == "goal_status"]
    assert [o["status"] for o in outcomes] == ["aborted"] * 3
    assert [o["goal_id"] for o in outcomes] == [1, 2, 3]
    # The same goal's repeated status stays suppressed.
    assert not [e for e in trial.step() if e.type == "goal_status"]


def test_trial_pose_estimate_resets_the_filter_with_a_spread() -> None:
    arena = load_arena("training")
    trial = Trial(arena, TrialConfig(mode="hi"), seed=3)
    trial.step()
    target = Pose2D(1.4, 2.0, 0.5)
    ev = trial.step(OperatorInput(pose_estimate=target))
    logged = [e.data for e in ev if e.type == "pose_estimate"]
    assert logged and logged[0]["x"] == pytest.approx(1.4) and logged[0]["std_xy"] == 0.5
    assert trial.localiser is not None
    p = trial.localiser.particles
    assert abs(p[:, 0].mean() - 1.4) < 0.1 and abs(p[:, 1].mean() - 2.0) < 0.1
    assert 0.35 < p[:, 0].std() < 0.65 and 0.15 < p[:, 2].std() < 0.4
    est = trial.snapshot().pose_estimate
    assert math.hypot(est.x - 1.4, est.y - 2.0) < 0.15
    # Without a particle filter the request is refused (and says why).
    truth = Trial(arena, TrialConfig(mode="hi", localisation="truth"), seed=3)
    ev = truth.step(OperatorInput(pose_estimate=target))
    assert [e.type for e in ev if "pose_estimate" in e.type] == ["pose_estimate_refused"]


def _goal_status(m: ServerMessage) -> bool:
    return isinstance(m, GoalStatusMessage)


def test_server_each_goal_gets_one_outcome_and_pose_estimate_is_driver_only(
        live_server: LiveServer) -> None:
    sid = live_server.create_session(arena="training", mode="hi", seed=4)

    async def scenario() -> None:
        async with await OcuClient.connect(live_server.url, sid) as c, \
                await OcuClient.connect(live_server.url, sid, role="observer") as obs:
            await c.next_state()
            outcomes: list[GoalStatusMessage] = []
            for _ in range(2):
                await c.goal(*WALL, 0.0)
                m = await c.wait_for(_goal_status, 5.0)
                assert isinstance(m, GoalStatusMessage)
                outcomes.append(m)
            assert [m.status for m in outcomes] == ["aborted", "aborted"]
            assert outcomes[0].goal_id is not None and outcomes[1].goal_id is not None
            assert outcomes[0].goal_id != outcomes[1].goal_id
            # The 2D Pose Estimate: an observer is refused, the driver's is applied and logged.
            await obs.send({"type": "pose_estimate", "x": 1.4, "y": 2.0, "theta": 0.5, "seq": 1})
            err = await obs.wait_for(lambda m: isinstance(m, ErrorMessage), 5.0)
            assert isinstance(err, ErrorMessage) and err.code == "not_driver"
            await c.send({"type": "pose_estimate", "x": 99.0, "y": 2.0, "seq": 50})
            err = await c.wait_for(lambda m: isinstance(m, ErrorMessage), 5.0)
            assert isinstance(err, ErrorMessage) and err.code == "out_of_map"
            await c.send({"type": "pose_estimate", "x": 1.4, "y": 2.0, "theta": 0.5, "seq": 51})
            ev = await c.wait_for(lambda m: isinstance(m, EventMessage)
                                  and m.name == "pose_estimate", 5.0)
            assert isinstance(ev, EventMessage) and ev.data["x"] == pytest.approx(1.4)
            st = await c.next_state()
            assert math.hypot(st.pose_estimate.x - 1.4, st.pose_estimate.y - 2.0) < 0.3

    run(scenario(), timeout=60.0)
    live_server.delete_session(sid)


def test_server_layers_only_on_request_and_small(live_server: LiveServer) -> None:
    sid = live_server.create_session(arena="training", mode="hi", seed=5)

    async def scenario() -> None:
        async with await OcuClient.connect(live_server.url, sid) as c, \
                await OcuClient.connect(live_server.url, sid, role="observer") as obs:
            # Nobody asked yet: no layers frames for 1 s.
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                m = await c.next_message(2.0)
                assert not isinstance(m, LayersMessage)
            # Give the robot's autonomy a goal so its local costmap is built.
            await c.loa("autonomy")
            await c.goal(0.8, 2.5, 1.57)
            await obs.send({"type": "layers", "layers": ["costmap", "particles"]})
            got: dict[str, Any] = {}
            end = time.monotonic() + 15.0
            while time.monotonic() < end and not got.get("costmap"):
                m = await obs.wait_for(lambda m: isinstance(m, LayersMessage), 5.0)
                assert isinstance(m, LayersMessage)
                got = {"costmap": m.costmap, "particles": m.particles}
            cm = got["costmap"]
            assert cm is not None, "no costmap layer"
            cells = np.frombuffer(base64.b64decode(cm.data_base64), dtype=np.uint8)
            assert cells.size == cm.width * cm.height and cm.resolution == pytest.approx(0.1)
            assert (cells == 254).any() or (cells == 253).any()  # walls near the start
            assert 10 <= len(got["particles"]) <= 120
            frame = m.model_dump_json(exclude_unset=True)
            assert len(frame) < 8000, len(frame)
            # The driver never subscribed: it gets none.
            c.drain()
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                assert not isinstance(await c.next_message(2.0), LayersMessage)
            await obs.send({"type": "layers", "layers": ["bogus"]})
            err = await obs.wait_for(lambda m: isinstance(m, ErrorMessage), 5.0)
            assert isinstance(err, ErrorMessage) and err.code == "invalid"

    run(scenario(), timeout=60.0)
    live_server.delete_session(sid)


def test_server_free_session_task_prompt_carries_items(live_server: LiveServer) -> None:
    sid = live_server.create_session(arena="training", mode="hi", seed=6)
    session = live_server.app.state.manager.get(sid)

    async def scenario() -> None:
        async with await OcuClient.connect(live_server.url, sid) as c:
            await c.next_state()
            loop = session._task.get_loop()
            loop.call_soon_threadsafe(session.trial.trigger_task, "mental_rotation")
            m = await c.wait_for(lambda m: isinstance(m, TaskPromptMessage), 5.0)
            assert isinstance(m, TaskPromptMessage)
            cards = (m.prompt.get("content") or {}).get("cards")
            assert cards and len(cards) == m.prompt["n_items"]
            assert isinstance(await c.next_state(), StateMessage)

    run(scenario(), timeout=30.0)
    live_server.delete_session(sid)


def test_camera_view_released_when_unwatched_and_limit_message() -> None:
    pytest.importorskip("viser")
    from ocu_server.api.camera import CameraConfig, CameraService

    arena = load_arena("training")
    alive = {"a": True, "b": True}

    def lookup(sid: str) -> Any:
        return arena, (lambda: Pose2D(0.8, 0.6, 1.57)), (lambda: alive.get(sid, False))

    svc = CameraService(lookup, config=CameraConfig(max_servers=1, connect_grace_s=0.5,
                                                    idle_release_s=0.5))
    try:
        port = svc.port_for("a")
        assert port and svc.port_for("a") == port  # one shared server per session
        with pytest.raises(RuntimeError, match="camera_max_views"):
            svc.port_for("b")
        end = time.monotonic() + 10.0
        while time.monotonic() < end and svc.running("a"):
            time.sleep(0.1)
        assert not svc.running("a"), "an unwatched view was not released"
        assert svc.port_for("b")  # the freed slot serves another session
    finally:
        svc.close()
