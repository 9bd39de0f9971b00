"""Snakemake glue: one task's rollout video (logic: vlaprobe.videos)."""

from vlaprobe.logs import setup_logging
from vlaprobe.videos import write_task_video

setup_logging(snakemake.log[0])
write_task_video(snakemake.wildcards.task, list(snakemake.input.rollouts), snakemake.input.predictions[0],
                 snakemake.output[0])
