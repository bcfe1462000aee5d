# A small study to try the tools in a few minutes (README "Walkthrough"): the training course,
# HI vs MI, perfect localisation, the mental-rotation baseline, no practice trial.
name: quickstart
description: Training course, HI vs MI with the baseline task; a quick demonstration study.
arena: training
design: latin_square
localisation: truth
conditions:
  - {name: HI, mode: hi, switcher: none}
  - {name: MI, mode: mi, switcher: fuzzy}
training: null
baseline: {task: mental_rotation, position: first}
trial_time_limit_s: 180
