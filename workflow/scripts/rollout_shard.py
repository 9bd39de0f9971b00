"""Snakemake glue: one rollout shard from the rule's params (logic: vlaprobe.rollouts)."""

from vlaprobe.logs import setup_logging
from vlaprobe.rollouts import RolloutJob, run_rollout_shard

setup_logging(snakemake.log[0])
run_rollout_shard(RolloutJob(**snakemake.params.job), snakemake.output[0], threads=snakemake.threads)
