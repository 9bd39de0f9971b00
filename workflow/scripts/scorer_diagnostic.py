"""Snakemake glue: one scorer-diagnostic job (logic: vlaprobe.calibration.run_scorer_diagnostic)."""

from vlaprobe.calibration import run_scorer_diagnostic
from vlaprobe.logs import setup_logging

setup_logging(snakemake.log[0])
run_scorer_diagnostic(dict(snakemake.params.job), snakemake.input.probe[0], snakemake.output[0],
                      threads=snakemake.threads)
