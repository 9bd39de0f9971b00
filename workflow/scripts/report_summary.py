"""Snakemake glue: the run summary in Markdown and HTML and its provenance (logic: vlaprobe.reporting.summary)."""

from pathlib import Path

from vlaprobe.reporting.summary import write_summary
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
tables_dir = Path(snakemake.input.tables[0]).parent if snakemake.input.tables else Path("results/tables")
write_summary(
    [tuple(f) for f in snakemake.params.facts],
    tables_dir,
    list(snakemake.input.plots),
    snakemake.output.md,
    snakemake.output.html,
    videos=list(snakemake.input.videos),
    preflight=list(snakemake.input.preflight),
    source=dict(snakemake.params.source),
    basedir=Path(snakemake.scriptdir).parents[1],  # the workflow's checkout: its commit
    contrasts=next(iter(snakemake.input.contrasts), None),
    provenance_out=snakemake.output.provenance,
    tables=list(snakemake.input.tables),
)
