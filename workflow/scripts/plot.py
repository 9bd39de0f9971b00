"""Snakemake glue: one report plot from its tables (logic: vlaprobe.reporting.plots)."""

from vlaprobe.reporting.plots import write_plot
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
inputs = {role: [paths] if isinstance(paths, str) else list(paths) for role, paths in snakemake.input.items()}
write_plot(snakemake.params.plot, inputs, snakemake.output[0], layer_order=dict(snakemake.params.layer_order))
