# @package _global_
# The default of `make all`: a small real experiment that finishes in minutes on 2 cores, with
# enough terrains for a meaningful oracle (about 40 train and 10 test terrains per family).
terrain:
  counts: {moderate: 50, large: 50}
  n_steps: 14          # 10 cycles + the 3-step ground-truth horizon / the oracle's 4-patch preview
  large_last_step: 7   # left at cycle 9, the last of rhp.max_cycles 10 (thesis ch. 7.4 window)
gait_tasks:
  objectives: [J1]
  slopes_deg: [0.0]
  n_speeds: 8
  n_durations: 5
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
  method: exhaustive   # 2-D: every pruned contact pattern as an NLP; agrees with Bonmin, ~6x faster
  exhaustive_refine_top: 4    # the 4 cheapest patterns again from 2 more random guesses each
  exhaustive_refine_inits: 2
augment:
  iterations: 3
validate:
  methods: [baseline, lg, lg-fallback]   # the issue's table: baseline vs LG-RHP
  n_episodes: 1      # per method / family: 6 episodes + 2 infeasible copies + 2 picture runs
  max_cycles: 4      # the first 4 executed cycles (~9 s simulated) of each planned episode
