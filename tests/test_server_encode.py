"""The fast frame encoders equal the reference encoding: ``state_frame`` vs
``state_message(...).model_dump_json``, the compiled Douglas-Peucker vs scikit-image, and a
session's published frames (state + events) vs the per-model encoding they replaced."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np
import pytest
from server_fixture import run
from skimage.measure import approximate_polygon

from ocu_server.api.encode import (
    event_messages,
    path_msg,
    scan_msg,
    state_frame,
    state_message,
    switcher_json,
)
from ocu_server.api.session import REFUSALS, ClientConn, Session
from ocu_server.api.settings import ServerSettings
from ocu_server.arena import load_arena
from ocu_server.geometry import Pose2D, Twist2D
from ocu_server.polyline import simplify
from ocu_server.trial import Trial, TrialConfig
from ocu_server.trial.runner import make_operator
from ocu_server.trial.types import Event, TrialState


def _reference(s: TrialState, scan: Any, path: Any, ack: int | None,
               sw: dict[str, Any] | bool | None) -> str:
    """The encoding before ``state_frame``: the model, dumped without the absent parts."""
    exclude = {k for k, v in (("scan", scan), ("path", path)) if v is None}
    return state_message(s, scan, path, ack, sw).model_dump_json(exclude=exclude)


def _states(arena: str, mode: str, switcher: str, operator: str,
            ticks: int) -> list[tuple[TrialState, list[Event]]]:
    a = load_arena(arena)
    trial = Trial(a, TrialConfig(mode=mode, switcher=switcher), seed=2)
    op = make_operator(operator, a, 2)
    events: list[Event] = []
    out = []
    for _ in range(ticks):
        events = trial.step(op.act(trial.snapshot(), events))
        out.append((trial.snapshot(), events))
    return out


@pytest.mark.parametrize(("arena", "mode", "switcher", "operator", "ticks"), [
    ("sim_maze", "autonomy", "fuzzy", "waypoints", 120),   # scan, path, switcher
    ("usar_office", "mi", "nemics", "waypoints", 120),     # negotiation, operator state
    ("usar_office", "mi", "hier", "waypoints", 60),        # intent
    ("training", "teleop", "none", "idle", 30),            # no switcher, no path
])
def test_state_frame_equals_the_model_encoding(arena: str, mode: str, switcher: str,
                                               operator: str, ticks: int) -> None:
    last_scan: float | None = None
    last_path: int | None = None
    seen: set[str] = set()
    for k, (s, _) in enumerate(_states(arena, mode, switcher, operator, ticks)):
        scan = path = None
        if s.scan is not None and s.scan.t != last_scan:
            scan, last_scan = scan_msg(s.scan, 181), s.scan.t
        if s.path_version != last_path:
            path, last_path = path_msg(s.path, s.path_version), s.path_version
        ack = None if k % 3 == 0 else 7 * k
        sw: dict[str, Any] | bool | None = switcher_json(s.switcher) if k % 2 else True
        ref = _reference(s, scan, path, ack, sw)
        new = state_frame(s, scan, path, ack, sw)
        assert new == ref  # byte for byte, so also json.loads(new) == json.loads(ref)
        seen |= {key for key, v in json.loads(ref).items() if v not in (None, [], {})}
    assert {"pose", "loa", "operator_state"} <= seen
    if mode == "autonomy":
        assert {"scan", "path", "switcher", "goal", "expert_cmd"} <= seen
    if switcher == "nemics":
        assert "negotiation" in seen
    if switcher == "none":
        assert "switcher" not in seen


def test_state_frame_equals_the_model_encoding_for_odd_values() -> None:
    """Weak comms, regions, no goal, non-finite numbers, an intent posterior, ``ack`` 0."""
    s, _ = _states("training", "teleop", "none", "idle", 3)[-1]
    odd = dataclasses.replace(
        s, goal=None, expert_cmd=None, error=math.nan, error_ema=math.inf,
        pose=Pose2D(1.23456789, -0.000049, 3.14159265), velocity=Twist2D(-0.0, 1e-7),
        comms={"latency_ms": 250, "jitter_ms": 12.5, "drop_rate": 0.1},
        active_regions=("noise_a", "weak_comms"), noise_active=True, completed=True,
        switcher={"kind": "x", "v": np.float64(0.5), "arr": np.arange(3), "nan": math.nan},
        intent={"goals": {"a": 0.25, "b": 0.75}}, negotiation={"state": "offer"},
        operator_state=None)
    for ack in (None, 0, 2**53):
        for sw in (True, None, {"kind": "y"}):
            assert state_frame(odd, None, None, ack, sw) == _reference(odd, None, None, ack, sw)
    scan = scan_msg(odd.scan, 181) if odd.scan is not None else None
    path = path_msg(np.array([[0.0, 0.0], [1.0, 0.0005], [2.0, 1.0]]), 4)
    assert state_frame(odd, scan, path, 1, True) == _reference(odd, scan, path, 1, True)
    assert state_frame(odd, None, path, 1, True) == _reference(odd, None, path, 1, True)


def _chains() -> list[np.ndarray[Any, Any]]:
    rng = np.random.default_rng(7)
    out: list[np.ndarray[Any, Any]] = []
    for n in (3, 4, 7, 40, 400):
        for _ in range(25):
            out.append(np.cumsum(rng.normal(0.0, 0.05, (n, 2)), axis=0))  # a random walk
            out.append(np.round(np.cumsum(rng.integers(-1, 2, (n, 2)) * 0.05, axis=0), 2))  # grid
            out.append(np.repeat(rng.normal(0.0, 1.0, (n, 2)), 2, axis=0))  # duplicates
    xs = np.linspace(0.0, 5.0, 300)
    out.append(np.column_stack([xs, 0.004 * np.sin(xs * 6.0)]))  # within tolerance: 2 points
    out.append(np.zeros((5, 2)))
    return out


def test_polyline_equals_scikit_image() -> None:
    for chain in _chains():
        for tol in (0.01, 0.05):
            ref = approximate_polygon(chain, tolerance=tol)  # type: ignore[no-untyped-call]
            got = simplify(chain, tol)
            assert got.shape == ref.shape and np.array_equal(got, ref)
    chain = _chains()[0]
    assert simplify(chain, 0.0) is chain


def test_polyline_equals_scikit_image_on_plans() -> None:
    """The plans a live session sends (sim_maze autonomy: re-plans along the route)."""
    plans, last = 0, None
    for s, _ in _states("sim_maze", "autonomy", "fuzzy", "waypoints", 400):
        if s.path_version == last or s.path is None or len(s.path) < 3:
            continue
        last = s.path_version
        pts = np.asarray(s.path, dtype=np.float64)[:, :2]
        ref = approximate_polygon(pts, tolerance=0.01)  # type: ignore[no-untyped-call]
        assert np.array_equal(simplify(pts, 0.01), ref)
        plans += 1
    assert plans >= 5


class _Recorder(Session):
    """A session whose broadcasts are recorded (no event loop ticking)."""

    published: list[list[tuple[str, bool]]]

    def _broadcast(self, frames: list[tuple[str, bool]]) -> None:
        self.published.append(frames)


def test_published_frames_equal_the_model_encoding() -> None:
    """A session's frames per tick (state, then its events) are the old per-model encoding:
    the state via ``state_message(...).model_dump_json`` and each event's messages."""

    async def go() -> None:
        a = load_arena("usar_office")
        trial = Trial(a, TrialConfig(mode="mi", switcher="nemics"), seed=1)
        s = _Recorder("t", a, trial, ServerSettings(), arena_name="usar_office", mode="mi",
                      switcher="nemics", seed=1, phase_s=0.0)
        s.published = []
        c = ClientConn("c", 64)
        s.attach(client=c)
        op = make_operator("waypoints", a, 1)
        events: list[Event] = []
        last_scan: float | None = None
        last_path: int | None = None
        kinds: set[str] = set()
        for k in range(200):
            inp = op.act(trial.snapshot(), events)
            if k == 5:
                inp = dataclasses.replace(inp, loa="teleoperation")  # an LOA change event
            events = trial.step(inp)
            state = trial.snapshot()
            s._publish(state, events, None)
            scan = path = None
            if state.scan is not None and state.scan.t != last_scan:
                scan, last_scan = scan_msg(state.scan, s.settings.scan_beams), state.scan.t
            if state.path_version != last_path:
                path, last_path = path_msg(state.path, state.path_version), state.path_version
            want = [(_reference(state, scan, path, s._ack, True), True)]
            for ev in events:
                if ev.type not in REFUSALS:
                    want += [(m.model_dump_json(), False) for m in event_messages(ev)]
                    kinds.add(ev.type)
            assert s.published[-1] == want
        assert "loa_changed" in kinds
        # the hello's state is the latest frame plus the latest scan and path
        hello = json.loads(s.hello(c).model_dump_json())["state"]
        assert hello["seq"] == 200 and hello["scan"] is not None and hello["path"] is not None
        assert hello == json.loads(state_message(
            trial.snapshot(), s._scan, s._path, s._ack, True).model_dump_json())

    run(go(), timeout=300.0)  # its own loop even where Playwright's sync API runs one
