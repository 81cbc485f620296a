# @package _global_
# Seconds: used by the tests. Same code paths as demo/paper, tiny sizes.
terrain:
  counts: {moderate: 2, large: 2}
  n_steps: 6
  large_first_step: 0  # landed at cycle 0, left at cycle 2 (rhp.max_cycles 3)
  large_last_step: 0
gait_tasks:
  objectives: [J1]
  slopes_deg: [0.0]
  n_speeds: 3
  n_durations: 2
parallel:
  n_jobs: 2
kinematics:
  n_samples: 1500
  max_facets_com: 16
formulation:
  knots_per_phase: 4
rhp:
  max_cycles: 3
solver:
  max_iter: 200
rollouts:
  split: all
  max_terrains_per_family: 1
  runs:
    - {method: baseline, prediction_steps: 1, families: [moderate]}
    - {method: baseline, prediction_steps: 2, families: [large]}
    - {method: mf2, prediction_steps: 1, families: [moderate]}
gait_search:
  method: exhaustive
  n_phases: 3
  knots_per_phase: 4
ground_truth:
  max_terrains_per_family: 2
oracle:
  hidden: [32, 32]
  epochs: 30
  patience: 10
  batch_size: 16
  learning_rate: 1.0e-3
augment:
  iterations: 2
  max_recovery_cycles: 2
lg_rollouts:
  split: all
  max_terrains_per_family: 1
validate:
  n_episodes: 1
  max_cycles: 1      # one step per episode (~2.5 s simulated); tests/test_sim.py walks 2
  settle_time: 0.3
  gif: false
  snapshots: false
  online_methods: [baseline]   # one closed-loop step per family (tests/test_planner.py walks 2)
  online_n_episodes: 1
  online_max_cycles: 1
