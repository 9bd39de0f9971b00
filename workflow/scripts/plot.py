"""Snakemake glue: one report plot from its tables (logic: vlaprobe.plots)."""

from vlaprobe.logs import setup_logging
from vlaprobe.plots import write_plot

setup_logging(snakemake.log[0])
inputs = {role: [paths] if isinstance(paths, str) else list(paths) for role, paths in snakemake.input.items()}
write_plot(snakemake.params.plot, inputs, snakemake.output[0], layer_order=dict(snakemake.params.layer_order))
