"""Point-to-point planning on a static map, for simulated operators and tools.

A thin convenience over :class:`~ocu_server.nav.global_planner.GlobalPlanner`: the costmap is
built once per map, the cost-to-go field once per goal; each :meth:`PathPlanner.plan` call is a
cheap traceback, so a driver may re-plan from where it is every second.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ocu_server.arena.occupancy import OccupancyMap
from ocu_server.nav.costmap import CostmapConfig, StaticCostmap
from ocu_server.nav.global_planner import GlobalPlanner, GlobalPlannerConfig


class PathPlanner:
    """Shortest safe paths (world frame, m) on a static map with the robot's inflation."""

    def __init__(self, static_map: OccupancyMap, costmap: CostmapConfig | None = None,
                 planner: GlobalPlannerConfig | None = None) -> None:
        self.costmap = StaticCostmap.from_map(static_map, costmap)
        self.planner = GlobalPlanner(self.costmap, planner)
        self._goal: tuple[float, float] | None = None
        self._goal_ok = False

    @property
    def reason(self) -> str:
        """Why the last plan failed ("ok" after a success)."""
        return self.planner.reason

    def plan(self, x0: float, y0: float, x1: float, y1: float
             ) -> npt.NDArray[np.float64] | None:
        """Path (N, 2) from (x0, y0) to (x1, y1), or None (see :attr:`reason`)."""
        if self._goal != (x1, y1):
            self._goal = (x1, y1)
            self._goal_ok = self.planner.set_goal(x1, y1)
        if not self._goal_ok:
            return None
        return self.planner.plan(x0, y0)
