"""Snakemake glue: the rescue and scorer-diagnostic table (logic: vlaprobe.reporting.tables.write_diagnostic_table)."""

from pathlib import Path

from vlaprobe.reporting.tables import write_diagnostic_table
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_diagnostic_table(
    list(snakemake.input),
    snakemake.params.units,
    str(Path(snakemake.output[0]).with_suffix("")),
    dict(snakemake.params.stopping),
)
