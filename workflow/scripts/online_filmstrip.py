"""Snakemake glue: the candidate filmstrip of one value-guided online job (logic: vlaprobe.reporting.filmstrips)."""

from vlaprobe.reporting.filmstrips import write_filmstrip
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
probe = snakemake.input.probe[0] if snakemake.input.probe else None
write_filmstrip(
    snakemake.params.job,
    probe,
    snakemake.input.replans,
    snakemake.output[0],
    embeddings=next(iter(snakemake.input.embeddings), None),
)
