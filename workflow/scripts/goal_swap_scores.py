"""Snakemake glue: every probe of one layer on its goal-swap shards (logic: vlaprobe.probes.shortcuts)."""

from vlaprobe.probes.shortcuts import score_goal_swap_shards
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
score_goal_swap_shards(
    {tuple(k): p for k, p in zip(snakemake.params.probe_keys, snakemake.input.probes)},
    list(snakemake.input.shards),
    snakemake.output[0],
)
