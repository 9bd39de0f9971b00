"""Snakemake glue: a family's declared design and its hash (logic: vlaprobe.online.design)."""

from vlaprobe.online.design import write_design
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_design(dict(snakemake.params.design), snakemake.output[0])
