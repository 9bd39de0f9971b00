"""Snakemake glue: merge every online job into the paired tables (logic: vlaprobe.tables)."""

from pathlib import Path

from vlaprobe.logs import setup_logging
from vlaprobe.tables import write_online_tables

setup_logging(snakemake.log[0])
write_online_tables(
    list(snakemake.input),
    {name: str(Path(snakemake.output[i]).with_suffix("")) for name, i in (("table3", 0), ("compute", 3), ("regime", 6))},
    snakemake.output.strategies,
    snakemake.output.contrasts,
    ceiling=snakemake.params.ceiling,
    n_boot=snakemake.params.bootstrap,
    probe_data=snakemake.params.probe_data,
)
