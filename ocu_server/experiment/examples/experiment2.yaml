# Experiment 2 of the 2017 EMICS study: office floor A -> B -> C -> D -> A, identify a victim
# and a hazard in each room; floor-plan annotation on leaving each area; teleop / HI / MI.
name: emics_experiment2
description: Real-building layout, teleop vs HI vs MI (12 operators in the original).
arena: usar_office
design: latin_square
conditions:
  - {name: teleop, mode: teleop, switcher: none}
  - {name: HI, mode: hi, switcher: none}
  - {name: MI, mode: mi, switcher: fuzzy}
training: {arena: training, mode: hi, switcher: none, time_limit_s: 300, max_collisions: 0}
trial_time_limit_s: 900
