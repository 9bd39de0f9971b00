"""Where every artifact of the DAG lives, for the rules and the CLI alike (one pattern per artifact).

Patterns are relative to the results directory and use Snakemake's wildcard syntax; :func:`result` fills
the wildcards it is given and leaves the others for Snakemake (``{task}`` stays ``{task}``).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

RESULTS = "results"
PATTERNS: dict[str, str] = {
    "rollout_shard": "rollouts/{suite}/{task}/block{block}.parquet",
    "feature_shard": "{stage}/{backbone}/{layer}/{suite}/{task}/block{block}.parquet",  # stage: features, goal_swap
    "instruction_embeddings": "instructions/{backbone}/{suite}.parquet",  # a sentence backbone's, once per suite
    "probe_output": "probes/{backbone}/{layer}/{target}/{split}/seed{seed}/{kind}.{ext}",
    "goal_swap_scores": "controls/goal_swap/{backbone}/{layer}.parquet",
    "online_episodes": "online/{family}/{server}/{task}/{strategy}.parquet",
    "online_replans": "online/{family}/{server}/{task}/{strategy}.replans.parquet",
    "rescue_branches": "online/rescue/{family}/{task}.parquet",
    "rescue_ends": "online/rescue/{family}/{task}.ends.parquet",  # each branch's end observation, for scoring
    "scorer_diagnostic": "online/diagnostic/{family}/{task}.parquet",
    "rollout_video": "videos/{suite}/{task}.mp4",
    "lerobot_dataset": "lerobot/{suite}",  # a directory: the rollouts as one LeRobot dataset
    "filmstrip": "plots/filmstrips/{family}/{task}.svg",
    "preflight": "preflight/policy.json",
    "demo_shard": "demos/{suite}/{task}/block{block}.parquet",
    "demo_feature_shard": "demos/efficientnet_lite0/{layer}/{suite}/{task}/block{block}.parquet",
    "policy_checkpoint": "policies/learned/policy.pt",
    "policy_training": "policies/learned/training.json",
}
PROBE_OUTPUTS = {"probe": "npz", "metrics": "json", "predictions": "parquet"}  # a probe run's files by kind


def result(name: str, results: str | Path = RESULTS, **wildcards: Any) -> str:
    """The path of artifact ``name`` under ``results`` with the given wildcards filled in."""
    if name not in PATTERNS:
        raise KeyError(f"unknown artifact {name!r}; known: {', '.join(PATTERNS)}")
    if "kind" in wildcards and "ext" not in wildcards and name == "probe_output":
        wildcards["ext"] = PROBE_OUTPUTS[wildcards["kind"]]
    filled = re.sub(r"\{(\w+)\}", lambda m: str(wildcards[m[1]]) if m[1] in wildcards else m[0], PATTERNS[name])
    return f"{Path(results).as_posix()}/{filled}"


def shard_paths(cfg: dict, name: str, results: str | Path = RESULTS, **wildcards: Any) -> list[str]:
    """Every block of every task of ``cfg`` for a per-shard artifact (``rollout_shard``, ``feature_shard``)."""
    from .selection import tasks_of

    return [result(name, results, suite=cfg["suite"], task=task, block=block, **wildcards)
            for task in tasks_of(cfg) for block in range(cfg["rollouts"]["blocks"])]
