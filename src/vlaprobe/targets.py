"""Probe targets computed from episode outcomes (paper section 3.1)."""

from __future__ import annotations

import numpy as np


def value_mc(T: int, success: bool, gamma: float = 0.99) -> np.ndarray:
    """Monte-Carlo value-like target of an episode of length ``T``: ``gamma**(T-1-t)`` if it succeeded, else 0."""
    if T < 0:
        raise ValueError(f"episode length must be >= 0, got {T}")
    if not 0.0 < gamma <= 1.0:
        raise ValueError(f"gamma must be in (0, 1], got {gamma}")
    if not success:
        return np.zeros(T, dtype=np.float64)
    return gamma ** (T - 1 - np.arange(T, dtype=np.float64))


def progress(T: int) -> np.ndarray:
    """``t / T`` for t = 0..T-1."""
    return np.arange(T, dtype=np.float64) / max(T, 1)


def time_to_go(T: int) -> np.ndarray:
    """``(T - t) / T`` for t = 0..T-1."""
    return (T - np.arange(T, dtype=np.float64)) / max(T, 1)


def episode_labels(T: int, success: bool, gamma: float = 0.99) -> dict[str, np.ndarray]:
    """The per-frame label columns of one episode, as the rollout contract defines them from its outcome and
    length: ``t``, ``T``, ``success``, ``value_mc``, ``progress``, ``time_to_go``."""
    return {
        "t": np.arange(T, dtype=np.int32),
        "T": np.full(T, T, np.int32),
        "success": np.full(T, bool(success)),
        "value_mc": value_mc(T, success, gamma),
        "progress": progress(T),
        "time_to_go": time_to_go(T),
    }


# Targets a probe can name: each is a rollout-frame column (``success`` as 0/1). ``value_mc`` is the paper's
# target; the others are nuisance targets that show what a probe of a feature family reads.
TARGETS = ("value_mc", "success", "progress", "time_to_go")


def target_values(frames, name: str) -> np.ndarray:
    """The float64 values of target ``name`` for the rows of a rollout frame table (polars or pyarrow)."""
    if name not in TARGETS:
        raise ValueError(f"unknown probe target {name!r}; known targets: {', '.join(TARGETS)}")
    col = frames[name] if hasattr(frames, "columns") else frames.column(name)
    return np.asarray(col.to_numpy(), dtype=np.float64)
