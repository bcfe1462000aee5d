"""ocu_server.experiment: human-subject studies on top of the Trial.

``study`` (StudyDefinition from YAML, counterbalancing), ``store`` (crash-safe SQLite),
``recorder`` (TrialRecorder: the per-tick log), ``session`` (prepare/run a planned trial),
``service`` (the experimenter-console API), ``metrics`` (from the log), ``export`` (CSV /
Parquet), ``cli`` (``ocu-sim study|metrics|export``), ``simulated`` (simulated participants),
``errors`` (StudyError). ``stats``, ``plots`` and ``report`` analyse exported results.
"""
