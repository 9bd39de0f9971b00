"""Result paths of a config: the DAG's layout (``vlaprobe.storage.layout``) over its tasks and blocks, for the rules
and the CLI alike."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..storage.layout import PATTERNS, PROBE_OUTPUTS, RESULTS, parse_result, result

__all__ = ["PATTERNS", "PROBE_OUTPUTS", "RESULTS", "parse_result", "result", "shard_paths"]


def shard_paths(cfg: dict, name: str, results: str | Path = RESULTS, **wildcards: Any) -> list[str]:
    """Every block of every task of ``cfg`` for a per-shard artifact (``rollout_shard``, ``feature_shard``)."""
    from .selection import tasks_of

    return [
        result(name, results, suite=cfg["suite"], task=task, block=block, **wildcards)
        for task in tasks_of(cfg)
        for block in range(cfg["rollouts"]["blocks"])
    ]
