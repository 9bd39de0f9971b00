"""Snakemake glue: the rollout shards as one LeRobot dataset (logic: vlaprobe.lerobot_dataset)."""

from vlaprobe.lerobot_dataset import export_lerobot
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
export_lerobot(list(snakemake.input), snakemake.output[0], repo_id=f"vlaprobe/{snakemake.wildcards.suite}")
