"""Snakemake glue: one rollout shard from the rule's params (logic: vlaprobe.rollouts)."""

from vlaprobe.rollouts import RolloutJob, run_rollout_shard
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_rollout_shard(RolloutJob(**snakemake.params.job), snakemake.output[0], threads=snakemake.threads)
