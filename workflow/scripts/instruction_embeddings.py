"""Snakemake glue: a sentence backbone's embeddings of the suite's instructions (logic: vlaprobe.features)."""

from vlaprobe.features import run_instruction_embeddings
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_instruction_embeddings(
    snakemake.params.backbone,
    snakemake.params.instructions,
    snakemake.output[0],
    threads=snakemake.threads,
)
