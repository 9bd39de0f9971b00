"""Snakemake glue: one task's rollout video (logic: vlaprobe.videos)."""

from vlaprobe.process import start_job
from vlaprobe.videos import write_task_video

start_job(snakemake.log[0])
write_task_video(
    snakemake.wildcards.task,
    list(snakemake.input.rollouts),
    snakemake.input.predictions[0],
    snakemake.output[0],
)
