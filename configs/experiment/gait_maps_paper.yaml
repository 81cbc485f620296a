# @package _global_
# Thesis Fig. 40-43 gait maps at thesis scale: 2-D half-cheetah J1 / J2, flat and 20 deg, on the
# paper formulation (4 phases, 10 knots), a 12 x 7 grid (0.2 m/s x 0.2 s) searched by our local
# search with the screening settings, 20 calibration + 50 test tasks per map drawn at random
# (gait_tasks.heldout_seed). Ours: each seed gait from 3 random guesses (a seed at a poor local
# minimum hid near-ties from the tie rule) and the map's classifier chosen by train CV among the
# thesis MLP and two random forests. Run: make gait-maps-paper (616 tasks, about 75 min on 2 cores).
defaults:
  - paper
  - _self_
gait_tasks:
  n_speeds: 12
  n_durations: 7
  n_test_random: 50
  n_calibration_random: 20
gait_search:
  method: local
  local_max_iter: 60
  local_restarts: 0
  local_beam: 1
  local_polish_top: 2
  local_retry_random: true
  local_seed_inits: 3
gait_map:
  classifier: cv
