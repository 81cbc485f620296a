# @package _global_
# The default of `make all`: a small real experiment that finishes in minutes on 2 cores, with
# enough terrains for a meaningful oracle (34 + 30 train and 6 + 10 test terrains, moderate + large). 50 + 50
# took 30.2 min on a fast VM day, 45 + 45 31.1 min on a slow one (2026-12-20, 1dedda4): both over
# the 30 min budget.
terrain:
  counts: {moderate: 40, large: 40}
  n_steps: 14          # 10 cycles + the 3-step ground-truth horizon / the oracle's 4-patch preview
  large_last_step: 7   # left at cycle 9, the last of rhp.max_cycles 10 (thesis ch. 7.4 window)
gait_tasks:
  objectives: [J1]
  slopes_deg: [0.0]
  n_speeds: 8
  n_durations: 5
  extra_groups:        # a small ANYmal J3 flat map for the release: 2 x 2 tasks in the
                       # thesis's 3-D range, by the local search (gait_search.per_model below)
    - {models: [anymal], objectives: [J3], slopes_deg: [0.0], speed_min: 0.2, speed_max: 0.8,
       duration_min: 0.6, duration_max: 0.9, n_speeds: 2, n_durations: 2, test_fraction: 0.0}
kinematics:
  n_samples: 4000
  max_facets_com: 16
formulation:
  knots_per_phase: 6
rhp:
  max_cycles: 10
solver:
  max_iter: 300
gait_search:
  method: local        # ours (pipeline.gait.local_search), the bench's 2-D screening preset: the same
                       # gait as the enumeration on 30/30 random bench tasks at ~1/5 of its time
                       # (4.3 vs 22.8 s median); method=exhaustive enumerates the pruned patterns
  local_max_iter: 60
  local_restarts: 0
  local_beam: 1
  local_polish_top: 2
  local_retry_random: true
  per_model:           # 3-D: 6396 pattern classes are out of reach; the local search, 6 knots per
                       # phase, one descent, the default iteration cap, no polish
    anymal: {method: local, knots_per_phase: 6, local_beam: 1, local_restarts: 0, local_max_iter: 150,
             local_polish_top: 0, local_retry_random: false}
augment:
  iterations: 3
lg_rollouts:
  every_iteration: true    # Table 6 on the held-out test terrains too
validate:
  methods: [baseline, baseline-wb, lg]   # the issue's table: baseline (thesis, ours) vs LG-RHP; lg-fallback walks online
  n_episodes: 1      # per method / family: 6 episodes + 2 infeasible copies + 2 picture runs
  max_cycles: 4      # the first 4 executed cycles (~9 s simulated) of each planned episode
  large_to_window: true   # ours: large terrains up to the end of their large-slope window (large_step + 3 <= 10 cycles), so the large row tests the slope
  online_n_episodes: 1   # closed loop: baseline-wb and lg-fallback on 1 moderate + 1 large test terrain
  online_max_cycles: 4   # the same 4 cycles
validate_gait:
  slope_fallback: flat_map   # the demo's ANYmal map is flat only: the 20 deg point selects on it (ours)
publish:
  name: demo             # the release's human tag (manifest name)
