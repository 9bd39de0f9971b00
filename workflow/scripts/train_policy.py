"""Snakemake glue: the learned policy from the demonstration shards (logic: vlaprobe.learned.train)."""

from vlaprobe.learned import run_training
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
features = {la: list(snakemake.input[f"features_{la}"]) for la in snakemake.params.layers}
run_training(
    list(snakemake.input.demos),
    features,
    snakemake.output.checkpoint,
    snakemake.output.training,
    snakemake.params.model,
    threads=snakemake.params.threads,
)
