# @package _global_
# Thesis Fig. 46 at thesis scale: the ANYmal J3 flat gait map on a 7 x 4 grid over v 0.2-0.8 m/s,
# T 0.6-0.9 s, + 20 calibration + 50 test tasks drawn at random (98 tasks). ANYmal is searched by
# our local search with two descents and no random restart ("two-descents": the enumeration's gait
# on 9/9 reference tasks at about a third of its time, artifacts/bench/gait_search_3d_presets.json).
# Run: make gait-map-3d-paper (about 2.5 core-hours), or spread the search over a cluster:
#   make cluster STAGE=gait-search JOBS=32 ARGS="experiment=gait_map_3d_paper ..."
defaults:
  - paper
  - _self_
gait_tasks:
  models: [anymal]
  objectives: [J3]
  slopes_deg: [0.0]
  speed_min: 0.2
  speed_max: 0.8
  duration_min: 0.6
  duration_max: 0.9
  n_speeds: 7
  n_durations: 4
  n_test_random: 50
  n_calibration_random: 20
gait_search:
  per_model:
    anymal: {method: local, local_beam: 2, local_restarts: 0}
