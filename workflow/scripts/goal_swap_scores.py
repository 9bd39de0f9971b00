"""Snakemake glue: every probe of one layer on its goal-swap shards (logic: vlaprobe.controls)."""

from vlaprobe.controls import score_goal_swap_shards
from vlaprobe.logs import setup_logging

setup_logging(snakemake.log[0])
score_goal_swap_shards(
    {tuple(k): p for k, p in zip(snakemake.params.probe_keys, snakemake.input.probes)},
    list(snakemake.input.shards),
    snakemake.output[0],
)
