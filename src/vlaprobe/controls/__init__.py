"""The stable public name of the probes' shortcut controls (DESIGN.md: ``from vlaprobe.controls import
matched_pair_accuracy``): same-task same-timestep matched pairs with a label-shuffle control, and goal-swap
scores. They live beside the probes, in :mod:`vlaprobe.probes.shortcuts`; this package re-exports them."""

from ..probes.shortcuts import (
    goal_swap_scores,
    goal_swap_summary,
    matched_pair_accuracy,
    matched_pair_table,
    score_goal_swap_shards,
)

__all__ = [
    "goal_swap_scores",
    "goal_swap_summary",
    "matched_pair_accuracy",
    "matched_pair_table",
    "score_goal_swap_shards",
]
