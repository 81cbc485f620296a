# Moderate (5-12 deg) and large-slope (one patch 17-26 deg) terrains (thesis ch. 7.3 / 7.4).
counts:
  moderate: 10
  large: 10
n_steps: 30
patch_length: 0.575
patch_width: 1.0
init_x_min: -0.2
init_x_max: 0.2
moderate_min_deg: 5.0
moderate_max_deg: 12.0
large_min_deg: 17.0
large_max_deg: 26.0
large_first_step: 2
large_last_step: 25   # the large slope within reach of 28-cycle episodes (it must be left by the last cycle)
test_fraction: 0.2
test_counts: {}      # ours: a fixed held-out set per family (ids <family>-test-<i>); needs test_fraction 0
