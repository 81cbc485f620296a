# The same jobs as processes on this machine (submitit's local executor): tests, a workstation.
defaults:
  - submitit_local
cpus_per_task: 1
timeout_min: 60
