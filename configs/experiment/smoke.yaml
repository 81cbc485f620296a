# @package _global_
# Seconds: used by the tests. Same code paths as demo/paper, tiny sizes.
terrain:
  counts: {moderate: 2, large: 2}
  n_steps: 6
gait_tasks:
  objectives: [J1]
  slopes_deg: [0.0]
  n_speeds: 3
  n_durations: 2
parallel:
  n_jobs: 2
