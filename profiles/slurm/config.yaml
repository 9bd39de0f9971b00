# Cluster runs: `snakemake --profile profiles/slurm` (pip install -e ".[slurm]" for the executor plugin).
# Each rule's threads and resources (mem_mb, runtime, gpu) become its sbatch request. Site settings go on
# the command line or in a copy of this file: --default-resources slurm_partition=... slurm_account=...
# Without a SLURM accounting database add: --slurm-status-command squeue --slurm-no-account
executor: slurm
jobs: 100
# Shared file systems lag: wait for outputs written on a compute node to appear here.
latency-wait: 60
rerun-incomplete: true
printshellcmds: true
# One submission per seed block: every backbone's features of one rollout shard, every online job of one
# (family, server), every probe seed of one (backbone, layer, target, split), every diagnosed task of a family
# (its rescue branches in one submission, which needs no probe, and their scoring in another), every
# screening of a family. A group job runs its members side by side within `cores` and the mem_mb below
# (both per submission), the rest in series. Tables, plots and the summary are local rules: seconds of
# work, run where snakemake runs.
group-components:
  - "features_{suite}_{task}_{block}=1000"
  - "online_{family}_{server}=1000"
  - "probes_{backbone}_{layer}_{target}_{split}=1000"
  - "diagnostic_{family}=1000"
  - "rescue_{family}=1000"
  - "screening_{family}=1000"
cores: 8
resources:
  - mem_mb=32000
