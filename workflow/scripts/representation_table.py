"""Snakemake glue: Table 1 from every probe's metrics (logic: vlaprobe.tables)."""

from pathlib import Path

from vlaprobe.process import start_job
from vlaprobe.tables import write_representation_table

start_job(snakemake.log[0])
write_representation_table(
    list(snakemake.input), str(Path(snakemake.output[0]).with_suffix("")), target=snakemake.params.target
)
