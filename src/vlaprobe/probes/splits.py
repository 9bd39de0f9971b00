"""Seeded train/test splits of a frame table (paper section 3.2).

``demo``: groups are (suite, task, init_index) — one LIBERO initial state, the "source demonstration" —
and held-out groups are drawn within each task, so every task is seen in training. ``task``: groups are
(suite, task) and whole tasks are held out. The same groups define the folds of the probe's CV.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from .. import seeds

SPLITS = ("demo", "task")


def split_groups(frames: pl.DataFrame, split: str) -> np.ndarray:
    """The group label of every row under ``split`` (strings)."""
    if split == "demo":
        expr = pl.format("{}/{}/{}", "suite", "task", "init_index")
    elif split == "task":
        expr = pl.format("{}/{}", "suite", "task")
    else:
        raise ValueError(f"unknown split {split!r}; known splits: {', '.join(SPLITS)}")
    return frames.select(expr.alias("g"))["g"].to_numpy()


def n_held_out(n: int, fraction: float, what: str) -> int:
    """Groups a split holds out of ``n``: ``fraction`` of them rounded, at least one and one fewer than all."""
    if n < 2:
        raise ValueError(f"{what}: {n} group(s); a split needs at least 2 to hold one out")
    return int(min(n - 1, max(1, round(fraction * n))))


def held_out_mask(frames: pl.DataFrame, split: str, test_fraction: float, seed: int) -> np.ndarray:
    """Boolean mask of the held-out rows: a seeded choice of groups (within each task for ``demo``)."""
    if not 0 < test_fraction < 1:
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction}")
    groups = split_groups(frames, split)
    held: list[str] = []
    if split == "task":
        names = np.unique(groups)
        rng = seeds.generator(seed, seeds.name_key("task_split"))
        held = list(
            rng.choice(names, n_held_out(len(names), test_fraction, "task split: tasks"), replace=False)
        )
    else:
        tasks = frames.select(pl.format("{}/{}", "suite", "task").alias("k"))["k"].to_numpy()
        for task in np.unique(tasks):
            names = np.unique(groups[tasks == task])
            rng = seeds.generator(seed, seeds.name_key("demo_split"), seeds.name_key(str(task)))
            k = n_held_out(len(names), test_fraction, f"demo split: initial states of {task}")
            held += list(rng.choice(names, k, replace=False))
    return np.isin(groups, np.asarray(held, dtype=groups.dtype))
