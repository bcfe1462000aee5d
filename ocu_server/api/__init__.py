"""ocu_server.api: the OCU server (FastAPI/uvicorn), the only way browsers reach a Trial.

Modules: ``app`` (:func:`create_app`), ``serve`` (``ocu-sim serve``: :func:`run_server`,
``add_serve_arguments``, ``serve_from_args``), ``settings`` (``ServerSettings``), ``protocol``
(protocol v1 messages, see ``docs/protocol.md``), ``session`` (real-time session, driver lease),
``manager`` (session registry), ``rest`` (``/api``), ``ws`` (``/ws/sessions/{id}``), ``encode``
(Trial objects -> messages), ``timing`` (tick statistics, rate limiter), ``camera`` (robot
view), ``layers`` (optional map layers: local costmap, particle cloud).
"""
