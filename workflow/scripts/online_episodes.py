"""Snakemake glue: one online job's episodes (logic: vlaprobe.online.run_online_job)."""

from vlaprobe.logs import setup_logging
from vlaprobe.online import OnlineJob, run_online_job

setup_logging(snakemake.log[0])
settings = dict(snakemake.params.job)
if settings["probe"] is not None:
    settings["probe"] = {**settings["probe"], "path": snakemake.input.probe[0]}
# Torch threads stay online.threads whatever the rule's threads (which also count the branch workers): a
# scorer's floats must not depend on the number of workers. Neither changes an episode; neither reruns a job.
online = snakemake.config["online"]
workers = min(online["branch_workers"], snakemake.threads)
run_online_job(OnlineJob(**settings, threads=min(online["threads"], snakemake.threads), branch_workers=workers),
               snakemake.output.episodes, snakemake.output.replans)
