"""Snakemake glue: one online job's episodes (logic: vlaprobe.online.run_online_job)."""

from vlaprobe.config import online_job_threads
from vlaprobe.online import OnlineJob, run_online_job
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
settings = dict(snakemake.params.job)
if settings["probe"] is not None:
    settings["probe"] = {
        **settings["probe"],
        "path": snakemake.input.probe[0],
        "embeddings": next(iter(snakemake.input.embeddings), None),
    }
run_online_job(
    OnlineJob(**settings, **online_job_threads(snakemake.config, snakemake.threads)),
    snakemake.output.episodes,
    snakemake.output.replans,
    design=next(iter(snakemake.input.design), None),
)
