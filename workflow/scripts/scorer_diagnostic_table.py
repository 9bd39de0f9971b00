"""Snakemake glue: the rescue and scorer-diagnostic table (logic: vlaprobe.tables.write_diagnostic_table)."""

from pathlib import Path

from vlaprobe.process import start_job
from vlaprobe.tables import write_diagnostic_table

start_job(snakemake.log[0])
write_diagnostic_table(
    list(snakemake.input), snakemake.params.units, str(Path(snakemake.output[0]).with_suffix(""))
)
