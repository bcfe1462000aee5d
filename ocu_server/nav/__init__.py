"""ocu_server.nav: the robot's autonomy and the EMICS expert (same code, different inputs).

- ``costmap``: costmap_2d-style cost grids (static + inflation, rolling local window).
- ``global_planner``: navfn-like potential (``skimage.graph.MCP_Geometric``), path extraction.
- ``dwa``: base_local_planner's TrajectoryPlanner with ``dwa: true``.
- ``navigator``: move_base-like goal handling, re-planning and recovery; ``expert_config()`` and
  ``autonomy_config()``.
- ``localization``: AMCL-like particle filter.
"""
