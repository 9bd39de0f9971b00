"""Snakemake glue: the policy preflight (logic: vlaprobe.preflight.run_preflight)."""

from vlaprobe.preflight import PreflightJob, run_preflight
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_preflight(PreflightJob(**snakemake.params.job), snakemake.output[0])
