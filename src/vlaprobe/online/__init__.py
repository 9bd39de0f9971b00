"""Online test-time selection: strategies over the policy's own sampled chunks, the probe as a scorer,
journaled per-server jobs, and the merge into paired statistics."""

from .job import EPISODE_SCHEMA, REPLAN_SCHEMA, OnlineJob, run_online_episode, run_online_job
from .merge import MergeError, check_pairing, contrast, load_episodes, strategy_table
from .scorer import ProbeScorer
from .strategies import STRATEGIES, make_strategy, zscore

__all__ = [
    "EPISODE_SCHEMA",
    "MergeError",
    "OnlineJob",
    "ProbeScorer",
    "REPLAN_SCHEMA",
    "STRATEGIES",
    "check_pairing",
    "contrast",
    "load_episodes",
    "make_strategy",
    "run_online_episode",
    "run_online_job",
    "strategy_table",
    "zscore",
]
