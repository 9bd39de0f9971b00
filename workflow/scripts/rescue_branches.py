"""Snakemake glue: one rescue-branch job of the scorer diagnostic (logic: vlaprobe.online.rescue)."""

from vlaprobe.online.rescue import run_rescue_branches
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_rescue_branches(
    dict(snakemake.params.job), snakemake.output.table, snakemake.output.ends, threads=snakemake.threads
)
