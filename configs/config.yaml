# Root config. Stages read only their own sections (see each stage's STAGE.config);
# `experiment=` picks the scale: smoke (seconds, tests), demo (default, minutes), paper.
defaults:
  - _self_
  - terrain: mixed
  - gait_tasks: half_cheetah
  - robot: talos
  - formulation: centroidal
  - solver: ipopt
  - solver@gait_search: bonmin
  - experiment: demo

seed: 0            # root seed; every task's seed is spawned from it (SeedSequence)
force: false       # true: recompute even if the artifact version exists
progress: true     # tqdm bars
paths:
  artifacts: artifacts   # relative to the repository root; move the whole store with paths.artifacts=/dir
parallel:
  n_jobs: -1                 # joblib workers; -1 = all cores
  max_failure_fraction: 0.0  # a stage fails at the end if more tasks than this fraction raise
  partition: ""              # "i/n": cluster array job i of n runs its slice of tasks, publishes nothing

kinematics:                  # reachability polytopes from sampled Talos configurations
  n_samples: 18000
  min_lateral: 0.18
  max_forward: 0.35
  min_com_height: 0.3
  max_facets_com: 24
  max_facets_foot: 16
  max_tries_factor: 50
  foot_margin: 0.0         # m, relative-footstep polytopes shrunk on every facet (the authors' 0.05 m side margin: infeasible first step, off; docs/thesis-reference.md)
rhp:                         # the receding-horizon loop (thesis ch. 7.1)
  max_cycles: 28
  initial_com: [0.0, 0.0, 0.75]
  initial_foot_y: 0.1
  retry_cold: true
  warm_start_source: same_side
  verify_steps: all
  lg_slack: {moderate: 0.6, large: 0.15, flat: 0.6}   # eq. 26 epsilon per family (thesis ch. 7.3 / 7.4)
  fallback_chain: [lg-wide, baseline-1, baseline-2]   # ours, lg-fallback: links tried after a failed LG cycle
  lg_wide_slack: 0.6         # eq. 26 slack of the lg-wide link
  fallback_budget: null      # ours: plan each lg-fallback / lg-gated / lg-lookahead cycle within f x its time budget (null: no clock)
  gate_quantile: {moderate: 0.95, large: 0.75, flat: 0.95}   # ours, lg-gated: cycles whose ensemble spread is above this validation quantile ...
  gate_chain: [baseline-2, baseline-1]   # ... are planned by these links first (then LG and the fallback chain)
  rescue: []                 # ours: re-solves of a failed cycle (cold, perturbed, iterations_x3, more_prediction); [] = thesis
  lg_guess: shifted          # the LG NLP's guess: shifted (the RHP's warm start) | oracle (ours: moved to the oracle's p*, t~, x*)
  lg_retry_cold: true        # a failed warm LG solve retried cold (retry_cold for the guided NLP)
  lg_max_iter: null          # ours: iteration cap of the online LG solves (null: solver.max_iter)
  start_projection: 0.0      # ours, planner only (0 = off): a start CoM not start_projection_margin inside the feet's CoM polytopes is moved there first, if that is at most this far (m)
  start_projection_margin: 0.003   # m inside the polytopes
rollouts:                    # which RHP variants run on which terrains (thesis Tables 2 and 5)
  split: test                # the held-out terrains (the learned methods run in lg-rollouts)
  max_terrains_per_family: -1
  runs:                      # the thesis's methods, then our extensions (mf1-L0, mf2-L, mf3-L)
    - {method: baseline, prediction_steps: 1, families: [moderate, large]}
    - {method: baseline, prediction_steps: 2, families: [large]}
    - {method: mf1, prediction_steps: 1, families: [moderate]}
    - {method: mf2, prediction_steps: 1, families: [moderate, large]}
    - {method: mf3, prediction_steps: 1, families: [moderate, large]}
    - {method: mf2-L, prediction_steps: 1, families: [moderate, large]}
    - {method: mf3-L, prediction_steps: 1, families: [moderate, large]}
    - {method: baseline-wb, prediction_steps: 1, families: [moderate, large]}   # planned for the whole-body sim (validate)
gait_map:                    # gait-map classifier (thesis ch. 9.3.3: 3 hidden layers, 230 neurons)
  hidden_layers: [80, 80, 70]
  activation: relu
  alpha: 1.0e-4
  max_iter: 2000
  test_fraction: 0.2
  seed: 0
  classifier: mlp            # mlp (thesis) | random-forest (ours) | cv (ours: the best of mlp / forest on vT / forest on log by train CV)
  features: vT               # vT | log (ours: log v, log T, log vT)
  n_trees: 300               # random-forest trees
  knn_densify: [4, 4]        # ours: k-NN warm starts also at the centres of a 4 x 4 grid over the train tasks'
                             # (v, T), each the map's gait solved and verified ([0, 0]: training solutions only)
ground_truth:                # oracle expert data D_0 (thesis ch. 6.2.2): traditional RHP, 3-step PH
  method: baseline
  prediction_steps: 3
  rescue: []                 # ours: re-solves of a failed cycle until one verifies (rhp.rescue's values); [] = thesis
  families: [moderate, large]
  split: train
  max_terrains_per_family: -1
  solver: {}                 # ours: solver settings replaced for the ground truth and augment's recoveries, e.g. {tol: 1.0e-4}
oracle_dataset:              # the authors' outlier limits, contact frame, on x_0 and x*
  drop_outliers: true
  outlier_limits: {vx: 0.5, vy: 0.5, vz: 0.225, Lx: 0.75, Ly: 0.75, Lz: 0.35}
oracle:                      # the oracle MLP (ch. 6.2.2: 4 x 256 ReLU; MSE, Adam lr 1e-4, 20 % validation: authors' code)
  hidden: [256, 256, 256, 256]
  learning_rate: 1.0e-4
  epochs: 2000
  batch_size: 64
  patience: 100
  validation_fraction: 0.2
  weight_decay: 0.0
  seed: 0
  dtype: float64
  min_terrains: 2
  target_std_floor: 0.01     # floor on each target's std in its unit (m, m/s, kg m^2/s, 1, s)
  ensemble: 1                # ours: K > 1 averages K MLPs (seeds seed..seed+K-1), folded into one
  symmetry: none             # ours: mirror fits both swing sides as one (right swings reflected y -> -y)
  early_stopping: mean       # held-out rows' squared error early stopping minimises: mean (MSE) | median (ours)
augment:                     # the oracle's incremental training (thesis ch. 6.2.2, Table 6)
  iterations: 5              # thesis: 5 (the last one is only evaluated)
  strategy: targeted         # targeted (thesis Fig. 21-d) | dagger (Fig. 21-c) | noise (Fig. 21-b)
  cycles_before: [1, 2, 3]   # targeted: recoveries start 1-3 cycles before each LG failure
  max_recovery_cycles: 8
  rejoin_position: 0.03      # m: recovery rejoins the ground truth (CoM position and footstep)
  rejoin_velocity: 0.1       # m/s
  dagger_max_starts: 10
  noise_position: 0.02
  noise_velocity: 0.05
  noise_momentum: 0.1
  patience: 0                # stop after this many iterations without a better LG success (0: off)
  recover_through_window: false   # ours: large-slope recoveries run at least to the cycle leaving the slope
  recovery_rescue: null       # ours: re-solves of a recovery's failed cycle (rhp.rescue's values); null = the ground truth's
  split: train
  max_terrains_per_family: -1
  seed: 0
lg_rollouts:                 # LG-RHP with the final augmented oracle (thesis ch. 7.3.3 / 7.4.3)
  methods: [lg, lg-fallback, lg-lookahead]   # lg: the thesis's; ours: lg-fallback re-plans a failed cycle, lg-lookahead also one whose next LG cycle fails
  families: [moderate, large]
  split: all                 # train (as the thesis reports) and test (held out) rows apart
  max_terrains_per_family: -1
  reuse_augment: true        # lg on augment's train terrains with the final oracle: taken from augment (same rollout)
  every_iteration: false     # ours: lg with every augmentation iteration's oracle on the test terrains too (Table 6 held out)
validate:                    # Talos whole-body validation in PyBullet (pipeline/sim)
  n_episodes: 2              # per method / prediction steps / family; -1 = all
  sources: [rollouts, lg-rollouts]   # planned episodes from these stages (same trajectories.parquet schema)
  methods: []                # only these methods (e.g. [baseline, lg, lg-fallback]); [] = every method found
  sim_rate_hz: 1000.0
  control_rate_hz: 1000.0    # placo DynamicsSolver QP rate (torques held between solves)
  settle_time: 1.0           # s standing after the plan's last knot
  swing_height: 0.08
  swing_outward: 0.0         # m, ours: the swing sole bows this far away from the other foot's column at mid-swing (the shin clears the seam); 0: off
  landing_margin: 0.01       # m: the 0.21 x 0.13 box sole is sent this far inside the landing patch's front/back edges (plan's foot: 0.22 x 0.12); < 0: off
  landing_margin_lateral: 0.03   # m: the same for its side edges, where a shin meets the neighbouring patch's raised seam (pipeline/sim/plan.py fit_footstep)
  max_cycles: -1             # cycles of each planned episode simulated; -1 = all
  gui: false
  infeasible_force_scale: 0.5   # one copy per family with the plan's forces x0.5: must be a failure
  gif: true
  gif_fps: 10.0
  snapshots: true
  # closed-loop online planning (ours, pipeline/sim/online.py): the publish release plans each
  # cycle from the simulated state; these methods on the first online_n_episodes test terrains per family
  online_methods: [baseline-wb, lg-fallback]   # baseline methods: 1 prediction step; lg / lg-fallback: the oracle; [] = none
  online_feedback: [com, com_vel, L, feet]     # measured quantities the next cycle starts from ([] = the prediction)
  online_n_episodes: 2
  online_max_cycles: -1      # -1: the rollouts' rhp.max_cycles
  planner_rhp: {}            # ours: released RHP settings the online / real-time planner uses instead (Planner.with_rhp), e.g. {lg_max_iter: 60}
  # real-time closed loop (ours, pipeline/sim/realtime.py): the online methods / terrains again with the sim on
  # its own clock and the planner in its own process; a plan not ready when its cycle ends is late
  realtime: false
  realtime_factor: 1.0       # simulated seconds per wall-clock second
  realtime_budget_s: -1.0    # > 0: also ready this long after the request (the authors' cap: 0.8); -1: off
  realtime_feedback: [com, com_vel, feet]  # offsets carried from a cycle's start to the next (not L: its roll flips every step)
  terrain_change: false      # ours (needs realtime): once more with the patch two steps ahead re-tilted mid-episode
  terrain_change_cycle: 2    # at the start of this cycle
  thresholds: {fall_base_height: 0.45, fall_tilt_deg: 45.0, com_rms_max: 0.05, landing_error_max: 0.05, mu: 0.3}
verify: full       # every read of a published artifact (inputs, cache hits) checks sizes and sha256; fast: sizes only
cluster:           # pipeline.cluster (make cluster): which stage, which step, which partition of how many
  stage: ""
  step: part       # inputs | part | collect
  part: 0
  jobs: 1
publish:                     # planner release (stage publish; pipeline.planner loads it)
  name: dev                  # human tag of the release
  method: baseline           # the planner's RHP without an oracle (and mode=baseline)
  prediction_steps: 1
evaluate:                    # held-out evaluation through the published planner (stage evaluate)
  gait_warm_starts: [knn, mean, none]
  gait_split: test
  cost_rtol: 0.01
  rhp_variants: [baseline-ps1, mf2-ps1, mf3-ps1, lg, lg-fallback]
  terrain_split: test
  max_terrains_per_family: 2
  max_cycles: 10
validate_gait:               # ANYmal executes map-selected gaits in PyBullet (pipeline/sim/anymal)
  robot: anymal
  objective: J3
  points:                    # (v m/s, T s, slope deg); each slope needs a map in the release (or slope_fallback)
    - {v: 0.45, T: 0.75, slope_deg: 0.0}
    - {v: 0.3, T: 0.9, slope_deg: 0.0}
    - {v: 0.45, T: 0.75, slope_deg: 20.0}
  slope_fallback: none       # none: a slope without a map fails before work; flat_map (ours): gait from the flat map, TO at the slope
  warm_start: knn
  n_cycles: 3
  swing_height: 0.03         # m, swing bump (ours: the plans' swings are 0.10-0.11 s; 0.05 m: the 20 deg point falls, 0.03: walks)
  infeasible_force_scale: 0.5   # point 0's plan with forces x0.5: must be a failure
  controller_check: true     # ours: per slope one synthetic nominal trot (not a plan) through the same controller
  com_drop: 0.07             # ours, diagnostic: each plan again with its CoM 7 cm lower (leg reach); 0 = off
  sim_rate_hz: 1000.0
  control_rate_hz: 1000.0
  mu: 0.6                    # the gait model's friction (robot/anymal)
  gif: true
  gif_fps: 12.0
  snapshots: true
  thresholds: {fall_base_height: 0.25, fall_tilt_deg: 45.0, com_rms_max: 0.05, orientation_rms_max_deg: 10.0, force_rms_max: 0.25, force_window: 0.1}
diagnosis:                   # rhp-diagnosis: failure anatomy and the perfect-oracle ceiling of LG-RHP
  anatomy: true
  anatomy_methods: [baseline, lg, lg-fallback]
  max_failures_per_run: -1
  ceiling: true
  ceiling_families: [moderate, large]
  ceiling_oracles: {train: replay, test: expert}   # replay: the ground truth's own targets; expert: a PS3 solve from the state
  ceiling_slacks: [family]   # eq. 26 slack: family (rhp.lg_slack), a number in [0, 0.99], or off
  expert_prediction_steps: 3
  expert_rescue: [cold, perturbed, iterations_x3, more_prediction]
  max_terrains_per_family: -1
  ceiling_noise: []          # ours: the train split's ceiling again with Gaussian noise on its targets, "<group|all>:<scale>"
  noise_sd:                  # at scale 1, per output (x, y, z): the large oracle's hold-out RMSE at 235 medium train terrains
    com: [0.021, 0.018, 0.035]           # m
    velocity: [0.024, 0.026, 0.030]      # m/s
    momentum: [0.0087, 0.0039, 0.0011]   # kg m^2/s
    footstep: [0.03, 0.03, 0.0]          # m, horizontal
    switching_times: [0.007, 0.10, 0.11] # s, cumulative
  noise_seed: 0
learning_curve:              # learning-curve: LG-RHP success on the test terrains vs oracle train terrains
  train_terrains: [6, 12, 24]   # per family, nested subsets of the ground truth's train terrains
  families: [moderate, large]
  rmse_holdout_fraction: 0.2    # of each family's train terrains: the fixed RMSE hold-out, never fitted on
  subset_seed: 0
  max_test_terrains_per_family: -1
  ceiling: true                 # the perfect-oracle (expert) line on the same test terrains
  expert_prediction_steps: 3
  expert_rescue: [cold, perturbed, iterations_x3, more_prediction]
rti:                         # ours, lg-rti: warm-started real-time iteration for the LG solve (pipeline.solvers.rti);
                             # no stage reads it yet (benchmarks.rhp runs it); off = the thesis's solve to convergence
  enabled: false
  iterations: 4              # full SQP steps (exact Lagrangian Hessian) before the verifier; rejected -> IPOPT
  qpsol: piqp                # casadi conic plugin: piqp | proxqp | osqp | qrqp | daqp | hpipm (hpipm: layout stagewise)
  qpsol_options: {}          # handed to casadi.conic as is, e.g. {piqp: {eps_abs: 1.0e-7}}
  layout: reference          # QP variable order: reference (the NLP's) | stagewise (pipeline.solvers.rti_qp)
  hessian: exact             # exact | projected | cost (per-stage PSD projection; both need layout stagewise)
  hessian_reg: 1.0e-6        # eigenvalue floor of the projected Hessians
  com_rows: all              # ours: all | near (only the CoM-polytope rows within com_row_margin of their bound; layout reference)
  com_row_margin: 0.05       # m; a dropped row the QP step violates joins and the QP is re-solved
