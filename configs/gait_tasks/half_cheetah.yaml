# Half-cheetah task grid (thesis Fig. 40-43): v 0.1-2.3 m/s, T 0.4-1.6 s, flat and 20 deg, J1 and J2.
models: [half_cheetah]
objectives: [J1, J2]
slopes_deg: [0.0, 20.0]
sampling: grid
n_speeds: 12
n_durations: 7
n_samples: 100
speed_min: 0.1
speed_max: 2.3
duration_min: 0.4
duration_max: 1.6
test_fraction: 0.2
# independent held-out tasks (ours): per map, uniform in the (v, T) box from heldout_seed (no
# grid uses it); n_calibration_random for the map's temperature scaling, n_test_random scored only
n_test_random: 0
n_calibration_random: 0
heldout_seed: 9191
# further task groups with their own ranges (each: fields of this section replaced for the group)
extra_groups: []
