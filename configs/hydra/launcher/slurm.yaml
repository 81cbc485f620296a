# SLURM array jobs through hydra-submitit-launcher (pipeline.cluster). Every field is overridable:
#   make cluster STAGE=rollouts JOBS=64 ARGS="... hydra.launcher.partition=cpu hydra.launcher.mem_gb=32"
defaults:
  - submitit_slurm
partition: null          # the SLURM partition (sbatch -p)
cpus_per_task: 16        # parallel.n_jobs inside a job follows it (-1 = every core SLURM gives the job)
mem_gb: 32
timeout_min: 240         # per job; a job cut off resumes from its finished shards on the next submit
array_parallelism: 64    # jobs of the array running at once
tasks_per_node: 1
nodes: 1
