# @package _global_
# The default of `make all`: a small real experiment that finishes in minutes on 2 cores.
terrain:
  counts: {moderate: 6, large: 6}
  n_steps: 30
gait_tasks:
  objectives: [J1]
  slopes_deg: [0.0]
  n_speeds: 8
  n_durations: 5
