"""Per-trial MCAP export: every channel read back with the mcap reader and every message validated
against the official Foxglove JSON schemas (tests/data/foxglove_schemas, MIT) or our own."""

from __future__ import annotations

import base64
import json
import math
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ocu_server.experiment.store import SAMPLE_COLUMNS, Store
from ocu_server.experiment.study import parse_study
from ocu_server.geometry import Pose2D
from ocu_server.trial.types import NO_INPUT, OperatorInput

mcap_reader = pytest.importorskip("mcap.reader")
jsonschema = pytest.importorskip("jsonschema")

SCHEMAS = Path(__file__).parent / "data" / "foxglove_schemas"


def _strict(schema: Any) -> Any:
    """The official schema with every listed property required and no others allowed (the
    official files list properties but require none): a message must be complete."""
    if isinstance(schema, dict):
        out = {k: _strict(v) for k, v in schema.items()}
        if out.get("type") == "object" and "properties" in out:
            out["required"] = list(out["properties"])
            out["additionalProperties"] = False
        return out
    if isinstance(schema, list):
        return [_strict(v) for v in schema]
    return schema


def _no_constants(token: str) -> float:
    raise AssertionError(f"non-JSON constant {token} in a message")


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """A real short MI trial on the training arena: a goal, LOA changes, a secondary task."""
    from ocu_server.experiment.mcap_export import export_trial_mcap
    from ocu_server.experiment.session import prepare_trial

    d = tmp_path_factory.mktemp("mcap")
    store = Store(d / "s.sqlite3")
    store.create_study(parse_study({"name": "m", "training": None, "arena": "training",
                                    "localisation": "amcl",
                                    "conditions": [{"name": "MI", "mode": "mi"}]}))
    store.register_participant("m", "P1")
    tr = store.next_trial("m", "P1")
    assert tr is not None
    run = prepare_trial(store, tr.id, simulated=True)
    run.recorder.add_events(run.trial.flush_events())
    for k in range(100):  # 5 s
        inp = NO_INPUT
        if k == 1:
            inp = OperatorInput(goal=Pose2D(2.4, 4.0, 1.5708))
        elif k == 2:
            inp = OperatorInput(loa="autonomy")
        elif k == 30:
            run.trial.trigger_task("mental_rotation")
            run.recorder.add_events(run.trial.flush_events())
        elif k == 40:
            inp = OperatorInput(task_answer={"item": 0, "response": "same"})
        elif k == 60:
            inp = OperatorInput(loa="teleoperation")
        run.recorder.record(run.trial.snapshot(), run.trial.step(inp))
    run.recorder.finish("completed", "test")
    out = export_trial_mcap(store, tr.id, d / "trial.mcap")
    log = store.load_log(tr.id)
    msgs: dict[str, list[tuple[Any, Any, Any]]] = defaultdict(list)
    with out.open("rb") as fh:
        reader = mcap_reader.make_reader(fh)
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            msgs[channel.topic].append((schema, channel, message))
    return {"msgs": msgs, "log": log, "store": store, "trial_id": tr.id, "summary": summary,
            "metadata": metadata, "path": out, "arena": run.trial.arena}


def test_every_message_validates(exported: dict[str, Any]) -> None:
    msgs = exported["msgs"]
    assert set(msgs) == {"/map", "/world", "/tf_static", "/tf", "/scan", "/plan", "/goal",
                         "/robot/pose", "/robot/pose_estimate", "/ocu/state", "/ocu/events",
                         "/log"}
    validators: dict[int, Any] = {}
    n = 0
    for topic, rows in msgs.items():
        for schema, channel, message in rows:
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            if schema.id not in validators:
                if schema.name.startswith("foxglove."):
                    official = SCHEMAS / f"{schema.name.removeprefix('foxglove.')}.json"
                    assert schema.data == official.read_bytes(), schema.name  # unchanged
                    sch = _strict(json.loads(official.read_bytes()))
                else:
                    assert schema.name in ("ocu.State", "ocu.Event")
                    sch = json.loads(schema.data)
                jsonschema.Draft202012Validator.check_schema(sch)
                validators[schema.id] = jsonschema.Draft202012Validator(sch)
            data = json.loads(message.data, parse_constant=_no_constants)
            errors = [e.message for e in validators[schema.id].iter_errors(data)]
            assert not errors, (topic, errors[:3])
            if "timestamp" in data:  # sim time: the message stamp is its log time
                ts = data["timestamp"]
                assert message.log_time == ts["sec"] * 1_000_000_000 + ts["nsec"], topic
            n += 1
    assert n == exported["summary"].statistics.message_count


def test_channels_hold_the_trial(exported: dict[str, Any]) -> None:
    msgs, log = exported["msgs"], exported["log"]
    n = len(log.samples["t"])
    assert n == 100
    for topic in ("/tf", "/robot/pose", "/robot/pose_estimate", "/ocu/state"):
        assert len(msgs[topic]) == n
    assert len(msgs["/ocu/events"]) == len(msgs["/log"]) == len(log.events)
    # sim time from 0 to the trial's end (ns)
    times = [m.log_time for rows in msgs.values() for _, _, m in rows]
    assert min(times) == 0 and max(times) == round(float(log.samples["t"][-1]) * 1e9)
    with exported["path"].open("rb") as fh:  # written in log-time order (chunks do not overlap)
        in_file = [m.log_time for _, _, m in mcap_reader.make_reader(fh).iter_messages(
            log_time_order=False)]
    assert in_file == sorted(in_file)
    state = [json.loads(m.data) for _, _, m in msgs["/ocu/state"]]
    assert list(state[0]) == ["timestamp", *SAMPLE_COLUMNS]
    assert [s["tick"] for s in state] == log.samples["tick"].tolist()
    assert state[50]["loa"] == "autonomy" and state[-1]["loa"] == "teleoperation"
    ev = [json.loads(m.data) for _, _, m in msgs["/ocu/events"]]
    changes = [e for e in ev if e["type"] == "loa_changed"]
    assert [(c["data"]["new"], c["data"]["initiator"]) for c in changes][:2] == [
        ("autonomy", "operator"), ("teleoperation", "operator")]
    assert changes[0]["summary"].startswith("LOA teleoperation -> autonomy by operator")
    kinds = {e["type"] for e in ev}
    assert {"task_prompt", "task_answer", "goal_status"} <= kinds
    logs = [json.loads(m.data) for _, _, m in msgs["/log"]]
    assert any(x["message"].startswith("task mental_rotation") for x in logs)
    goal = json.loads(msgs["/goal"][0][2].data)
    assert goal["pose"]["position"]["x"] == pytest.approx(2.4)
    meta = exported["metadata"]["ocu-sim.trial"]
    assert meta["participant"] == "P1" and meta["condition"] == "MI" and meta["started_at"]


def test_map_grid_is_the_static_map(exported: dict[str, Any]) -> None:
    occ = exported["arena"].static_map
    (_, _, m), = exported["msgs"]["/map"]
    assert m.log_time == 0
    g = json.loads(m.data)
    cells = np.frombuffer(base64.b64decode(g["data"]), dtype=np.uint8).reshape(-1, 5)
    assert g["column_count"] == occ.width and len(cells) == occ.width * occ.height
    assert g["row_stride"] == 5 * occ.width and g["cell_size"]["x"] == occ.resolution
    grid = cells[:, 0].view(np.int8).reshape(occ.height, occ.width)
    assert np.array_equal(grid, occ.data)  # row 0 = lowest y, like the OccupancyGrid
    assert g["pose"]["position"]["x"] == occ.origin_x
    rgba = cells[:, 1:].reshape(occ.height, occ.width, 4)
    assert (rgba[occ.data == 100][:, :3] == 0).all()
    assert (rgba[occ.data == 0][:, :3] > 200).all()


def test_frames_scans_and_plan(exported: dict[str, Any]) -> None:
    msgs, log = exported["msgs"], exported["log"]
    static = json.loads(msgs["/tf_static"][0][2].data)["transforms"]
    assert {(t["parent_frame_id"], t["child_frame_id"]) for t in static} == {
        ("map", "odom"), ("base_link", "laser")}
    laser = next(t for t in static if t["child_frame_id"] == "laser")
    assert laser["translation"]["x"] == pytest.approx(-0.15)
    tf = json.loads(msgs["/tf"][70][2].data)["transforms"]
    by_child = {t["child_frame_id"]: t for t in tf}
    assert by_child["base_link"]["parent_frame_id"] == "odom"
    assert by_child["base_link"]["translation"]["x"] == pytest.approx(log.samples["est_x"][70])
    assert by_child["base_link_truth"]["parent_frame_id"] == "map"
    assert by_child["base_link_truth"]["translation"]["y"] == pytest.approx(log.samples["y"][70])
    q = by_child["base_link_truth"]["rotation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(log.samples["theta"][70])

    scans = exported["store"].load_scans(exported["trial_id"])
    assert len(msgs["/scan"]) == len(scans) == 50  # 10 Hz for 5 s
    sc = json.loads(msgs["/scan"][10][2].data)
    assert sc["frame_id"] == "laser" and len(sc["ranges"]) == 271
    assert sc["end_angle"] == pytest.approx(math.radians(135.0))
    rec = scans[10].ranges
    finite = np.isfinite(rec)
    assert np.allclose(np.array(sc["ranges"])[finite], rec[finite], atol=1e-3)
    assert all(r == math.inf for r, f in zip(sc["ranges"], finite, strict=True) if not f)

    plans = [json.loads(m.data) for _, _, m in msgs["/plan"]]
    assert plans[0]["poses"] == []  # no goal, no plan at t = 0
    shown = [p for p in plans if p["poses"]]
    assert shown and len(shown[0]["poses"]) >= 2
    end = shown[0]["poses"][-1]["position"]
    assert math.hypot(end["x"] - 2.4, end["y"] - 4.0) < 0.3  # the plan leads to the goal


def test_no_return_is_json_infinity() -> None:
    """JSON has no Infinity literal: a no-return beam is written 1e999, which both Python and
    JavaScript (Foxglove's JSON.parse) read as +Infinity."""
    from ocu_server.experiment.mcap_export import scan_message
    from ocu_server.experiment.scans import ScanRecord

    sc = ScanRecord(tick=2, t=0.1, laser_x=0.0, laser_y=0.0, laser_theta=0.0, angle_min=-1.0,
                    angle_increment=0.5, range_min=0.02, range_max=30.0,
                    ranges=np.array([1.0, np.inf, 2.5, np.inf, 29.99]))
    text = scan_message(sc).decode()
    assert "Infinity" not in text and text.count("1e999") == 2
    back = json.loads(text, parse_constant=_no_constants)
    assert back["ranges"] == [1.0, math.inf, 2.5, math.inf, 29.99]
    assert back["end_angle"] == pytest.approx(1.0)
    node = shutil.which("node")
    if node is not None:
        js = "const m = JSON.parse(require('fs').readFileSync(0, 'utf8'));" \
             "process.stdout.write(String(m.ranges.map(r => r === Infinity)))"
        res = subprocess.run([node, "-e", js], input=text, capture_output=True, text=True,
                             timeout=30, check=True)
        assert res.stdout == "false,true,false,true,false"


def test_state_schema_types_every_column() -> None:
    from ocu_server.experiment.mcap_export import event_schema, state_schema

    sch = state_schema()
    assert sch["required"] == ["timestamp", *SAMPLE_COLUMNS]
    for c in SAMPLE_COLUMNS:
        assert sch["properties"][c]["description"] != c  # every column described, with units
    v = jsonschema.Draft202012Validator(event_schema())
    bad = {"timestamp": {"sec": 0, "nsec": 0}, "seq": 0, "t": 0.0, "type": "loa_changed",
           "summary": "", "data": {"new": "autonomy"}}
    assert any("initiator" in e.message for e in v.iter_errors(bad))


def test_export_without_scans_and_world(exported: dict[str, Any], tmp_path: Path) -> None:
    from ocu_server.experiment.mcap_export import export_trial_mcap

    out = export_trial_mcap(exported["store"], exported["trial_id"], tmp_path / "t.mcap",
                            scans=False, world=False)
    with out.open("rb") as fh:
        topics = {ch.topic for ch in mcap_reader.make_reader(fh).get_summary().channels.values()}
    assert "/scan" not in topics and "/world" not in topics and "/map" in topics
    assert not list(tmp_path.glob("*.part"))
