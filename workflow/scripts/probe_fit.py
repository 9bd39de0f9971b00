"""Snakemake glue: one seeded ridge probe of one backbone layer (logic: vlaprobe.probes.run_probe)."""

from vlaprobe.probes import run_probe
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_probe(
    list(snakemake.input.features),
    list(snakemake.input.rollouts),
    {k: snakemake.output[k] for k in ("probe", "metrics", "predictions")},
    threads=snakemake.threads,
    info=snakemake.params.info,
    **snakemake.params.settings,
)
