# Experiment 1 of the 2017 EMICS study: simulated maze, A -> B -> A, HI / MI / RI within
# subjects, counterbalanced; mental-rotation secondary task (10 cards); baseline = the task alone.
name: emics_experiment1
description: Simulated arena, HI vs MI vs RI (16 operators in the original).
arena: sim_maze
design: latin_square
conditions:
  - {name: HI, mode: hi, switcher: none}
  - {name: MI, mode: mi, switcher: fuzzy}
  - {name: RI, mode: ri, switcher: fuzzy}
training: {arena: training, mode: hi, switcher: none, time_limit_s: 300, max_collisions: 0}
baseline: {task: mental_rotation, position: first}
trial_time_limit_s: 900
