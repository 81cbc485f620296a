# @package _global_
# Thesis scale (ch. 7, ch. 9): 3852 moderate and 6245 large-slope terrains; the half-cheetah
# maps on a fine (v, T) grid for J1/J2 on flat ground and 20 deg. Meant for a cluster or days.
terrain:
  counts: {moderate: 3852, large: 6245}
  n_steps: 30
gait_tasks:
  objectives: [J1, J2]
  slopes_deg: [0.0, 20.0]
  n_speeds: 23
  n_durations: 13
gait_search:
  method: bonmin
  n_restarts: 50
augment:
  iterations: 5
oracle:
  batch_size: 256   # ~83k (moderate) / ~135k (large) rows per family; 64-row float64 steps (~3 ms on the dev VM) would be ~4-7 s per epoch
  patience: 50
publish:
  name: paper             # the release's human tag (manifest name)
