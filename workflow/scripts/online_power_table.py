"""Snakemake glue: the online power table from the screenings (logic: vlaprobe.reporting.tables)."""

from pathlib import Path

from vlaprobe.reporting.tables import write_power_table
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_power_table(
    list(snakemake.input), dict(snakemake.params.planned), str(Path(snakemake.output[0]).with_suffix(""))
)
