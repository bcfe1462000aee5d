"""What the live Foxglove view publishes for one session, as encoded messages: the channels of
the MCAP export (:mod:`ocu_server.experiment.mcap_export`: same topics, schemas and frames).

Pure (no ``foxglove-sdk``): it runs where the session's Trial is, i.e. in the server process
for an in-process session and in the worker process for a worker's session, whose messages
then travel over the worker's pipe to the front, which owns the Foxglove server
(:mod:`ocu_server.api.foxglove_live`). A message is ``(topic, log time ns, JSON bytes)``; log
times are the session's simulated time (ns since its start).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ocu_server.experiment import mcap_export as fx
from ocu_server.experiment.recorder import sample_row
from ocu_server.experiment.scans import ScanRecord
from ocu_server.experiment.store import SAMPLE_COLUMNS
from ocu_server.trial.types import Event, TrialState

__all__ = ["DROPPABLE", "LATCHED", "TOPICS", "FeedMessage", "FoxgloveFeed"]

#: (topic, log time ns, JSON bytes)
FeedMessage = tuple[str, int, bytes]

#: topic -> schema name (``ocu.*``: our JSON schemas; else ``foxglove.<name>``)
TOPICS: dict[str, str] = {
    "/map": "Grid", "/world": "Grid", "/tf_static": "FrameTransforms",
    "/tf": "FrameTransforms", "/scan": "LaserScan", "/plan": "PosesInFrame",
    "/goal": "PoseInFrame", "/robot/pose": "PoseInFrame", "/robot/pose_estimate": "PoseInFrame",
    "/log": "Log", "/ocu/state": "ocu.State", "/ocu/events": "ocu.Event",
}
#: re-sent to every client that subscribes (the last message of each)
LATCHED = ("/map", "/world", "/tf_static", "/plan", "/goal")
#: superseded by the next tick's: a congested worker pipe may drop them (never events or plans)
DROPPABLE = frozenset(("/tf", "/robot/pose", "/robot/pose_estimate", "/ocu/state", "/scan"))


class FoxgloveFeed:
    """One session's messages: :meth:`opening` once, then :meth:`tick` per simulation tick.

    ``scan_beams``: the scan is decimated to at most this many beams (every k-th beam)."""

    def __init__(self, scan_beams: int = 271) -> None:
        self.scan_beams = max(2, int(scan_beams))
        self._seq = 0
        self._last_scan_t: float | None = None
        self._last_path_version: int | None = None

    @staticmethod
    def opening(arena: Any, laser: Any) -> list[FeedMessage]:
        """The latched messages of a session: the static map, the world, the static frames
        (``laser``: the trial's laser config, for the base_link -> laser mount)."""
        return [("/map", 0, fx.dumps(fx.grid_message(arena.static_map))),
                ("/world", 0, fx.dumps(fx.grid_message(arena.world))),
                ("/tf_static", 0, fx.dumps(fx.static_transforms(
                    {"mount_x": laser.mount_x, "mount_y": laser.mount_y})))]

    def tick(self, state: TrialState, events: list[Event]) -> tuple[int, list[FeedMessage]]:
        """(simulated time ns of ``state``, this tick's messages)."""
        ns = fx.sim_ns(state.t)
        p, e = state.pose, state.pose_estimate
        pose, est = (p.x, p.y, p.theta), (e.x, e.y, e.theta)
        out: list[FeedMessage] = [
            ("/tf", ns, fx.dumps(fx.frame_transforms(ns, pose, est))),
            ("/robot/pose", ns, fx.dumps(
                {"timestamp": fx.stamp(ns), "frame_id": "map", "pose": fx.pose_dict(*pose)})),
            ("/robot/pose_estimate", ns, fx.dumps(
                {"timestamp": fx.stamp(ns), "frame_id": "map", "pose": fx.pose_dict(*est)})),
        ]
        row = dict(zip(SAMPLE_COLUMNS, sample_row(state), strict=True))
        out.append(("/ocu/state", ns, fx.dumps(fx.state_message(ns, row))))
        sc = state.scan
        if sc is not None and sc.t != self._last_scan_t:
            self._last_scan_t = sc.t
            step = max(1, math.ceil(len(sc.ranges) / self.scan_beams))
            r = np.asarray(sc.ranges[::step], dtype=np.float64)
            r = np.where(np.isfinite(r) & (r < sc.range_max), r, math.inf)
            lp = sc.laser_pose
            rec = ScanRecord(tick=state.tick, t=sc.t, laser_x=lp.x, laser_y=lp.y,
                             laser_theta=lp.theta, angle_min=sc.angle_min,
                             angle_increment=sc.angle_increment * step, range_min=0.0,
                             range_max=sc.range_max, ranges=r)
            out.append(("/scan", fx.sim_ns(sc.t), fx.scan_message(rec)))
        if state.path_version != self._last_path_version:
            self._last_path_version = state.path_version
            pts = (np.zeros((0, 2)) if state.path is None
                   else np.asarray(state.path, dtype=np.float64).reshape(len(state.path), -1))
            out.append(("/plan", ns, fx.dumps(fx.plan_message(ns, pts[:, :2]))))
        for ev in events:
            d = {"seq": self._seq, "t": ev.t, "type": ev.type, **ev.data}
            self._seq += 1
            ens = fx.sim_ns(ev.t)
            out.append(("/ocu/events", ens, fx.dumps(fx.event_message(d))))
            out.append(("/log", ens, fx.dumps(fx.log_message(d))))
            goal = fx.goal_message(d)
            if goal is not None:
                out.append(("/goal", ens, fx.dumps(goal)))
        return ns, out
