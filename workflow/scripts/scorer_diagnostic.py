"""Snakemake glue: one scoring job of the scorer diagnostic (logic: vlaprobe.online.diagnostic)."""

from vlaprobe.online.diagnostic import run_scorer_diagnostic
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_scorer_diagnostic(
    dict(snakemake.params.scoring),
    snakemake.input.probe[0],
    snakemake.input.branches,
    snakemake.input.ends,
    snakemake.output[0],
    threads=snakemake.threads,
    embeddings=next(iter(snakemake.input.embeddings), None),
)
