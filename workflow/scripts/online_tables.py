"""Snakemake glue: merge every online job into the paired tables (logic: vlaprobe.reporting.tables)."""

from vlaprobe.reporting.tables import write_online_tables
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_online_tables(
    list(snakemake.input.episodes),
    {
        name: snakemake.params.stems[stem]
        for name, stem in (("table3", "online"), ("compute", "online_compute"), ("regime", "online_regime"))
    },
    snakemake.output.strategies,
    snakemake.output.contrasts,
    ceiling=snakemake.params.ceiling,
    n_boot=snakemake.params.bootstrap,
    probe_data=snakemake.params.probe_data,
    designs=list(snakemake.input.designs),
)
