"""Per-trial MCAP export that Foxglove opens (optional extra: the ``mcap`` package).

Topics (JSON messages, ``jsonschema`` encoding; log time = trial wall start + simulated t):
``/robot/pose`` and ``/robot/pose_estimate`` (``foxglove.PoseInFrame``, frame ``map``),
``/ocu/state`` (one sample row: commanded/expert velocity, LOA, error, noise, region, ...),
``/ocu/events`` (every logged event).
"""

from __future__ import annotations

import json
import math
from datetime import datetime
from pathlib import Path
from typing import Any

from ocu_server.experiment.errors import StudyError
from ocu_server.experiment.store import SAMPLE_COLUMNS, Store

__all__ = ["export_trial_mcap"]

_POSE_SCHEMA = {
    "type": "object", "title": "foxglove.PoseInFrame",
    "properties": {
        "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"},
                                                        "nsec": {"type": "integer"}}},
        "frame_id": {"type": "string"},
        "pose": {"type": "object", "properties": {
            "position": {"type": "object", "properties": {
                "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}}},
            "orientation": {"type": "object", "properties": {
                "x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"},
                "w": {"type": "number"}}}}}}}
_ANY_SCHEMA = {"type": "object"}


def _pose_msg(ns: int, x: float, y: float, theta: float) -> bytes:
    return json.dumps({
        "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
        "frame_id": "map",
        "pose": {"position": {"x": x, "y": y, "z": 0.0},
                 "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(theta / 2),
                                 "w": math.cos(theta / 2)}}}).encode()


def export_trial_mcap(store: Store, trial_id: int, path: str | Path) -> Path:
    """Write one trial's log as an MCAP file; raises StudyError without the ``mcap`` package."""
    try:
        from mcap.writer import CompressionType, Writer
    except ImportError as exc:
        raise StudyError("export_format", "MCAP export needs the mcap package "
                         "(pip install mcap)") from exc
    try:
        import zstandard  # noqa: F401
        compression = CompressionType.ZSTD
    except ImportError:
        compression = CompressionType.NONE
    log = store.load_log(trial_id)
    tr = log.trial
    t0 = 0
    if tr.started_at:
        t0 = int(datetime.fromisoformat(tr.started_at).timestamp() * 1e9)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".part")
    with tmp.open("wb") as fh:
        w = Writer(fh, compression=compression)
        w.start(profile="", library="ocu-sim")
        pose_schema = w.register_schema("foxglove.PoseInFrame", "jsonschema",
                                        json.dumps(_POSE_SCHEMA).encode())
        any_schema = w.register_schema("ocu.Json", "jsonschema", json.dumps(_ANY_SCHEMA).encode())
        meta = {"participant": tr.participant, "condition": tr.condition,
                "trial_id": str(tr.id), "seed": str(tr.seed)}
        ch_pose = w.register_channel("/robot/pose", "json", pose_schema, meta)
        ch_est = w.register_channel("/robot/pose_estimate", "json", pose_schema, meta)
        ch_state = w.register_channel("/ocu/state", "json", any_schema, meta)
        ch_ev = w.register_channel("/ocu/events", "json", any_schema, meta)
        s = log.samples
        n = len(s["t"])
        cols = list(SAMPLE_COLUMNS)
        for i in range(n):
            ns = t0 + round(float(s["t"][i]) * 1e9)
            w.add_message(ch_pose, ns, _pose_msg(ns, float(s["x"][i]), float(s["y"][i]),
                                                 float(s["theta"][i])), ns, i)
            w.add_message(ch_est, ns, _pose_msg(ns, float(s["est_x"][i]), float(s["est_y"][i]),
                                                float(s["est_theta"][i])), ns, i)
            row: dict[str, Any] = {}
            for c in cols:
                v = s[c][i]
                v = v.item() if hasattr(v, "item") else v
                row[c] = None if isinstance(v, float) and math.isnan(v) else v
            w.add_message(ch_state, ns, json.dumps(row).encode(), ns, i)
        for ev in log.events:
            ns = t0 + round(float(ev["t"]) * 1e9)
            w.add_message(ch_ev, ns, json.dumps(ev, default=str).encode(), ns, int(ev["seq"]))
        w.finish()  # type: ignore[no-untyped-call]
    tmp.replace(out)
    return out
