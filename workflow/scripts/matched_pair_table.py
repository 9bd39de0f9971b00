"""Snakemake glue: Table 2 from the primary probe and its seed/layer runs (logic: vlaprobe.reporting.tables)."""

from pathlib import Path

from vlaprobe.reporting.tables import write_matched_pair_tables
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_matched_pair_tables(
    snakemake.input.primary,
    dict(zip(snakemake.params.names, snakemake.input.runs)),
    str(Path(snakemake.output[0]).with_suffix("")),
    snakemake.output.runs,
    min_gap=snakemake.params.min_gap,
    seed=snakemake.params.seed,
    rows=snakemake.params.rows,
)
