# Shared helpers: config validation (schema + LIBERO names, before any job runs) and target lists.
from vlaprobe.config import (
    ConfigError,
    backbone_batch_size,
    backbone_entry,
    backbone_layers,
    backbone_thread_counts,
    goal_swap_backbones,
    rollout_job,
    suite_instructions,
    tasks_of,
    validate_config,
)

try:
    config.update(validate_config(config))
except ConfigError as exc:
    raise WorkflowError(str(exc))

SUITE = config["suite"]
TASKS = tasks_of(config)
BLOCKS = list(range(config["rollouts"]["blocks"]))
LAYERS = backbone_layers(config)
THREADS = backbone_thread_counts(config)


wildcard_constraints:
    suite=r"[a-z0-9_]+",
    task=r"[a-z0-9_]+",
    block=r"\d+",


def rollout_shards():
    return expand(
        "results/rollouts/{suite}/{task}/block{block}.parquet",
        suite=SUITE,
        task=TASKS,
        block=BLOCKS,
    )


def feature_shards(stage="features", backbones=None):
    """Every shard of a feature stage ("features" or "goal_swap") for the given backbone names."""
    return [
        path
        for name in backbones or LAYERS
        for path in expand(
            "results/{stage}/{backbone}/{layer}/{suite}/{task}/block{block}.parquet",
            stage=stage,
            backbone=name,
            layer=LAYERS[name],
            suite=SUITE,
            task=TASKS,
            block=BLOCKS,
        )
    ]
