"""Snakemake glue: the candidate filmstrip of one value-guided online job (logic: vlaprobe.filmstrips)."""

from vlaprobe.filmstrips import write_filmstrip
from vlaprobe.process import start_job

start_job(snakemake.log[0])
probe = snakemake.input.probe[0] if snakemake.input.probe else None
write_filmstrip(
    snakemake.params.job,
    probe,
    snakemake.input.replans,
    snakemake.output[0],
    embeddings=next(iter(snakemake.input.embeddings), None),
)
