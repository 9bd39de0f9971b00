"""Snakemake glue: per-task success and length table of the rollout shards (logic: vlaprobe.rollouts)."""

from vlaprobe.rollouts import summarize_shards
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
summarize_shards(list(snakemake.input), snakemake.output[0])
