"""Where every artifact of the DAG lives (one pattern per artifact), and what a path of that layout names.

Patterns are relative to the results directory and use Snakemake's wildcard syntax; :func:`result` fills
the wildcards it is given and leaves the others for Snakemake (``{task}`` stays ``{task}``). Readers call
:func:`parse_result` to learn which artifact a path claims to be (its suite, task, block, backbone, ...), and
check the file's own identity record against it, so that a file copied to another artifact's path is refused.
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
    "online_screening": "online/screening/{family}/{task}.parquet",  # paired greedy/random units, physics only
    "online_design": "online/{family}/design.json",  # a family's declared design and its hash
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
# What a wildcard may be when a path is parsed (the Snakefile's wildcard constraints where they are stricter).
_WILDCARD = {
    "block": r"\d+",
    "seed": r"\d+",
    "stage": r"features|goal_swap",
    "kind": "|".join(PROBE_OUTPUTS),
    "ext": "|".join(PROBE_OUTPUTS.values()),
}
_INTEGERS = ("block", "seed")


def result(name: str, results: str | Path = RESULTS, **wildcards: Any) -> str:
    """The path of artifact ``name`` under ``results`` with the given wildcards filled in."""
    if name not in PATTERNS:
        raise KeyError(f"unknown artifact {name!r}; known: {', '.join(PATTERNS)}")
    if "kind" in wildcards and "ext" not in wildcards and name == "probe_output":
        wildcards["ext"] = PROBE_OUTPUTS[wildcards["kind"]]
    filled = re.sub(
        r"\{(\w+)\}", lambda m: str(wildcards[m[1]]) if m[1] in wildcards else m[0], PATTERNS[name]
    )
    return f"{Path(results).as_posix()}/{filled}"


def _regex(name: str) -> re.Pattern:
    parts = re.split(r"(\{\w+\})", PATTERNS[name])
    body = "".join(
        f"(?P<{p[1:-1]}>{_WILDCARD.get(p[1:-1], '[^/]+')})" if p.startswith("{") else re.escape(p)
        for p in parts
    )
    return re.compile(rf"(?:^|/){body}$")


def parse_result(name: str, path: str | Path) -> dict[str, Any] | None:
    """The wildcards of artifact ``name`` that ``path`` names (integers for block and seed), or None where the
    path does not follow the DAG's layout (a file a user placed elsewhere: nothing is claimed)."""
    m = _regex(name).search(Path(path).as_posix())
    if not m:
        return None
    return {k: int(v) if k in _INTEGERS else v for k, v in m.groupdict().items()}
