# Snakemake profile for a SLURM cluster (snakemake-executor-plugin-slurm, pinned in
# requirements.lock). Every job is a SLURM job; the heavy rules' threads, memory and run time
# come from the config section `resources` (workflow/schemas/config.schema.yaml), the light
# rules' from default-resources and set-resources below.
#   snakemake --profile profiles/slurm all_tables
#   snakemake --profile profiles/slurm --cores 32 all_tables   # 32 threads per heavy job
# Command-line options override what is here. Set your site's account and partition (or
# copy this folder and edit it), e.g. --default-resources slurm_account=lab slurm_partition=cpu
executor: slurm
jobs: 100               # SLURM jobs queued or running at once
cores: 16               # under a cluster executor: the most threads one job gets (a heavy
                        # rule's `threads` default to it; resources.threads in the config
                        # sets them without capping)
local-cores: 1          # the target rules (all, all_tables) run where Snakemake runs
latency-wait: 60        # seconds for a job's outputs to appear on a shared file system
rerun-incomplete: true  # outputs of a job killed by SLURM (time, memory) are redone
keep-going: true        # one dataset's failure does not stop the others
retries: 0              # a failed job is reported with its log; rerun the command to resume
max-status-checks-per-second: 1
default-resources:
  mem_mb: 2000          # light rules: tables, figures, merges
  runtime: 30           # minutes
  # slurm_account: mylab
  # slurm_partition: cpu
set-resources:          # per-rule overrides of what the config gives
  download:
    runtime: 240        # minutes: archives of several GB
  extract:
    runtime: 120
    mem_mb: 4000
  # dense_mvs:          # COLMAP's CUDA PatchMatch (dense.backend cuda asks for gpu=1)
  #   slurm_partition: gpu
