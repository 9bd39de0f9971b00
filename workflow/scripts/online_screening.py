"""Snakemake glue: one family task's paired greedy/random screening (logic: vlaprobe.online.regime)."""

from vlaprobe.online.regime import run_screening
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_screening(dict(snakemake.params.job), snakemake.output[0])
