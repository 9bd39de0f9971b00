"""Snakemake glue: per-task success and length table of the rollout shards (logic: vlaprobe.rollouts)."""

from vlaprobe.logs import setup_logging
from vlaprobe.rollouts import summarize_shards

setup_logging(snakemake.log[0])
summarize_shards(list(snakemake.input), snakemake.output[0])
