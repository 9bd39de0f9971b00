"""Snakemake glue: the learned policy from the demonstration shards (logic: vlaprobe.learned.train)."""

from vlaprobe.learned import run_training
from vlaprobe.logs import setup_logging

setup_logging(snakemake.log[0])
n = len(snakemake.input.demos)
layers = snakemake.params.layers
features = {la: list(snakemake.input.features[i * n:(i + 1) * n]) for i, la in enumerate(layers)}
run_training(list(snakemake.input.demos), features, snakemake.output.checkpoint, snakemake.output.training,
             snakemake.params.model, threads=snakemake.threads)
