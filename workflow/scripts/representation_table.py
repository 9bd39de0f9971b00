"""Snakemake glue: Table 1 from every probe's metrics (logic: vlaprobe.tables)."""

from pathlib import Path

from vlaprobe.logs import setup_logging
from vlaprobe.tables import write_representation_table

setup_logging(snakemake.log[0])
write_representation_table(list(snakemake.input), str(Path(snakemake.output[0]).with_suffix("")),
                           target=snakemake.params.target)
