"""Optional map layers for the OCU (RViz-like displays): the robot's local costmap and its
particle cloud, streamed only to clients that asked for them (``layers`` command), decimated to
keep the frames small (~2 kB costmap, ~2.5 kB cloud at 2 Hz).

Read-only: the navigator's latest inflated window and a copy of the particles are read after a
tick; nothing here changes the Trial or runs on its hot paths.
"""

from __future__ import annotations

import base64
from typing import Any

import numpy as np

from ocu_server.api.protocol import CostmapLayerMsg, LayersMessage

LAYER_RATE_HZ = 2.0  # layer frames per second (the local costmap updates at the nav rate)
COSTMAP_CELL_M = 0.1  # decimated costmap cell (m): 4 x 4 of the navigator's 0.025 m cells
MAX_PARTICLES = 120  # cloud points sent (every k-th particle)
UNKNOWN = 255


def costmap_layer(navigator: Any, cell_m: float = COSTMAP_CELL_M) -> CostmapLayerMsg | None:
    """The navigator's local costmap window max-pooled to ``cell_m`` (m), or None before its
    first update (or without a local costmap). Unknown (255) only where a block is all unknown,
    so an obstacle is never hidden by the decimation."""
    local = getattr(navigator, "local", None)
    if local is None or getattr(local, "_costmap", None) is None:
        return None
    cm = local.costmap
    data = np.asarray(cm.data)
    k = max(1, round(cell_m / float(cm.resolution)))
    h, w = (data.shape[0] // k) * k, (data.shape[1] // k) * k
    if h == 0 or w == 0:
        return None
    signed = data[:h, :w].astype(np.int16)
    signed[signed == UNKNOWN] = -1
    pooled = signed.reshape(h // k, k, w // k, k).max(axis=(1, 3))
    out = np.where(pooled < 0, UNKNOWN, pooled).astype(np.uint8)
    return CostmapLayerMsg.model_construct(
        resolution=round(float(cm.resolution) * k, 6), width=int(out.shape[1]),
        height=int(out.shape[0]), origin_x=round(float(cm.origin_x), 4),
        origin_y=round(float(cm.origin_y), 4),
        data_base64=base64.b64encode(out.tobytes()).decode("ascii"))


def particle_layer(localiser: Any, limit: int = MAX_PARTICLES) -> list[tuple[float, float, float]]:
    """Every k-th particle (at most ``limit``) rounded to cm / 0.01 rad; [] without a filter."""
    if localiser is None:
        return []
    p = np.asarray(localiser.particles)
    if len(p) == 0:
        return []
    step = max(1, -(-len(p) // limit))
    sub = np.round(p[::step], 2)
    return [(float(x), float(y), float(th)) for x, y, th in sub]


def layers_message(trial: Any, t: float, wanted: frozenset[str]) -> LayersMessage:
    """One ``layers`` frame with the subscribed layers (``costmap``, ``particles``)."""
    kw: dict[str, Any] = {}
    if "costmap" in wanted:
        kw["costmap"] = costmap_layer(trial.autonomy)
    if "particles" in wanted:
        kw["particles"] = particle_layer(trial.localiser)
    return LayersMessage.model_construct(type="layers", t=round(float(t), 4), **kw)
