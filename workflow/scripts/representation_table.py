"""Snakemake glue: Table 1 from every probe's metrics (logic: vlaprobe.reporting.tables)."""

from pathlib import Path

from vlaprobe.reporting.tables import write_representation_table
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_representation_table(
    list(snakemake.input), str(Path(snakemake.output[0]).with_suffix("")), target=snakemake.params.target
)
