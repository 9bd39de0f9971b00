"""Snakemake glue: one online job's episodes (logic: vlaprobe.online.run_online_job)."""

from vlaprobe.logs import setup_logging
from vlaprobe.online import OnlineJob, run_online_job

setup_logging(snakemake.log[0])
settings = dict(snakemake.params.job)
if settings["probe"] is not None:
    settings["probe"] = {**settings["probe"], "path": snakemake.input.probe[0]}
# threads and branch workers change no episode (volatile fields): a change reruns nothing
workers = min(snakemake.config["online"]["branch_workers"], snakemake.threads)
run_online_job(OnlineJob(**settings, threads=snakemake.threads, branch_workers=workers), snakemake.output.episodes,
               snakemake.output.replans)
