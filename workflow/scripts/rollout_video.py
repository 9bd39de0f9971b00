"""Snakemake glue: one task's rollout video (logic: vlaprobe.reporting.videos)."""

from vlaprobe.reporting.videos import write_task_video
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
write_task_video(
    snakemake.wildcards.task,
    list(snakemake.input.rollouts),
    snakemake.input.predictions[0],
    snakemake.output[0],
)
