"""Snakemake glue: the policy preflight (logic: vlaprobe.preflight.run_preflight)."""

from vlaprobe.logs import setup_logging
from vlaprobe.preflight import PreflightJob, run_preflight

setup_logging(snakemake.log[0])
run_preflight(PreflightJob(**snakemake.params.job), snakemake.output[0])
