# Root config. Stages read only their own sections (see each stage's STAGE.config);
# `experiment=` picks the scale: smoke (seconds, tests), demo (default, minutes), paper.
defaults:
  - _self_
  - terrain: mixed
  - gait_tasks: half_cheetah
  - experiment: demo

seed: 0            # root seed; every task's seed is spawned from it (SeedSequence)
force: false       # true: recompute even if the artifact version exists
progress: true     # tqdm bars
paths:
  artifacts: artifacts   # relative to the repository root; move the whole store with paths.artifacts=/dir
parallel:
  n_jobs: -1                 # joblib workers; -1 = all cores
  max_failure_fraction: 0.0  # a stage fails at the end if more tasks than this fraction raise
