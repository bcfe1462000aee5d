# The lab's later switchers on the same arena, operators and metrics (issue 12): HI (no
# switcher), EMICS (fuzzy), HierEMICS (operator state, then intent, then error) and NEMICS
# (negotiated hand-over) in MI, within subjects, counterbalanced; mental-rotation secondary task.
# Run it headless: ocu-sim batch --study ocu_server/experiment/examples/experiment_switchers.yaml
#   --participants 4 --workers 2 --db /tmp/switchers.sqlite3; then ocu-sim analyze.
# HierEMICS's intent candidates are sim_maze's waypoints A, B plus its intent_goals (east_room,
# hall). NEMICS: the metrics add proposals / accepted / refused / timed out per trial.
name: switchers_sim_maze
description: HI vs EMICS vs HierEMICS vs NEMICS on the simulated maze (A -> B -> A).
arena: sim_maze
design: latin_square
conditions:
  - {name: HI, mode: hi, switcher: none}
  - {name: EMICS, mode: mi, switcher: fuzzy}
  - {name: HierEMICS, mode: mi, switcher: hier}
  - {name: NEMICS, mode: mi, switcher: nemics}
training: {arena: training, mode: hi, switcher: none, time_limit_s: 300, max_collisions: 0}
baseline: {task: mental_rotation, position: first}
trial_time_limit_s: 900
