"""Snakemake glue: the goal-swap summary and per-task tables (logic: vlaprobe.reporting.tables)."""

from pathlib import Path

from vlaprobe.reporting.tables import write_goal_swap_tables
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_goal_swap_tables(
    list(snakemake.input),
    str(Path(snakemake.output[0]).with_suffix("")),
    str(Path(snakemake.output[3]).with_suffix("")),
)
