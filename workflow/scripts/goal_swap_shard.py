"""Snakemake glue: goal-swap features of one rollout shard, one output per layer (logic: vlaprobe.features)."""

from vlaprobe.features import named_parts, run_goal_swap_shard
from vlaprobe.runtime import start_job

start_job(snakemake.log[0])
run_goal_swap_shard(
    snakemake.params.backbone,
    snakemake.input[0],
    dict(zip(snakemake.params.layers, snakemake.output)),
    instructions=snakemake.params.instructions,
    frames=snakemake.params.frames,
    seed=snakemake.params.seed,
    batch_size=snakemake.params.batch_size,
    threads=snakemake.threads,
    parts=named_parts(dict(snakemake.input.items()), snakemake.params.layers),
    embeddings=dict(snakemake.input.items()).get("embeddings"),
)
