"""Shortcut controls of a probe (paper sections 3.3 and the goal-swap appendix).

Matched pairs: within each (task, timestep) group, every pair of rows whose labels differ by at least
``min_gap``; the probe is right when the higher-label row scores higher, ties count half. The label-shuffle
control swaps which member of each pair counts as the positive one, by a seeded coin per pair, and should
sit at chance. Goal swap: the probe's score of a frame under its own instruction minus under another task's,
with how far the features moved.
"""

from __future__ import annotations

import numpy as np
import polars as pl

from .. import seeds
from ..storage import parquet


def _pairs(df: pl.DataFrame, min_gap: float) -> pl.DataFrame:
    """All (low, high) pairs of rows sharing task and t whose labels differ by >= min_gap."""
    rows = df.select("task", "t", "label", "score").with_row_index("i")
    pairs = rows.join(rows, on=["task", "t"], suffix="_hi").filter(
        pl.col("label_hi") - pl.col("label") >= min_gap - 1e-12
    )
    return pairs.sort("i", "i_hi").select("task", "t", pl.col("score").alias("score_lo"), pl.col("score_hi"))


def matched_pair_table(df: pl.DataFrame, min_gap: float = 0.2, seed: int = 0) -> pl.DataFrame:
    """Per task and overall (task = "all"): n_pairs, pair_acc, shuffle_acc and their gap.

    ``df`` has columns ``task``, ``t``, ``label`` and ``score`` (one row per frame).
    """
    missing = {"task", "t", "label", "score"} - set(df.columns)
    if missing:
        raise ValueError(f"matched pairs need columns task, t, label, score; missing {sorted(missing)}")
    if min_gap <= 0:
        raise ValueError(f"min_gap must be > 0, got {min_gap}")
    pairs = _pairs(df, min_gap)
    hi, lo = pairs["score_hi"].to_numpy(), pairs["score_lo"].to_numpy()
    correct = np.where(hi > lo, 1.0, np.where(hi == lo, 0.5, 0.0))
    flip = seeds.generator(seed, seeds.name_key("label_shuffle")).random(len(correct)) < 0.5
    shuffled = np.where(flip, 1.0 - correct, correct)
    scored = pairs.select("task").with_columns(pl.Series("correct", correct), pl.Series("shuffled", shuffled))
    per_task = (
        scored.group_by("task")
        .agg(
            pl.len().alias("n_pairs"),
            pl.col("correct").mean().alias("pair_acc"),
            pl.col("shuffled").mean().alias("shuffle_acc"),
        )
        .sort("task")
    )
    overall = pl.DataFrame(
        {
            "task": ["all"],
            "n_pairs": [len(correct)],
            "pair_acc": [float(correct.mean()) if len(correct) else float("nan")],
            "shuffle_acc": [float(shuffled.mean()) if len(correct) else float("nan")],
        }
    )
    out = pl.concat(
        [overall, per_task.with_columns(pl.col("n_pairs").cast(pl.Int64))], how="vertical_relaxed"
    )
    return out.with_columns((pl.col("pair_acc") - pl.col("shuffle_acc")).alias("gap"))


def matched_pair_accuracy(df: pl.DataFrame, min_gap: float = 0.2, seed: int = 0) -> dict:
    """Overall matched-pair accuracy, its label-shuffle control and the number of pairs."""
    row = matched_pair_table(df, min_gap, seed).row(0, named=True)
    return {"pair_acc": row["pair_acc"], "shuffle_acc": row["shuffle_acc"], "n_pairs": int(row["n_pairs"])}


def goal_swap_scores(swap: pl.DataFrame, probe) -> pl.DataFrame:
    """Per (frame, swap) row of a goal-swap shard: the probe's score under the own and the swapped goal,
    their difference (original minus swapped), and the features' L2 distance and cosine similarity
    (identical features have cosine exactly 1)."""
    a = np.stack(swap["feature_orig"].to_numpy()).astype(np.float64)
    b = np.stack(swap["feature"].to_numpy()).astype(np.float64)
    s_orig, s_swap = probe.predict(a), probe.predict(b)
    same = np.all(a == b, axis=1)
    norms = np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)
    cos = np.where(same, 1.0, np.einsum("ij,ij->i", a, b) / np.where(norms > 0, norms, 1.0))
    return swap.select("episode_id", "t", "task", "swap_task").with_columns(
        pl.Series("score_orig", s_orig),
        pl.Series("score_swap", s_swap),
        pl.Series("delta", s_orig - s_swap),
        pl.Series("feature_l2", np.linalg.norm(a - b, axis=1)),
        pl.Series("cosine", np.clip(cos, -1.0, 1.0)),
    )


def goal_swap_summary(scores: pl.DataFrame, by: list[str] | None = None) -> pl.DataFrame:
    """Pairs, mean score delta, fraction of pairs where the own goal scores higher, mean feature L2 and
    cosine; overall, or per ``by`` columns."""
    aggs = [
        pl.len().alias("pairs"),
        pl.col("delta").mean().alias("score_delta"),
        (pl.col("delta") > 0).mean().alias("pos_frac"),
        pl.col("feature_l2").mean().alias("feature_l2"),
        pl.col("cosine").mean().alias("cosine"),
    ]
    return scores.group_by(by).agg(aggs).sort(by) if by else scores.select(aggs)


def score_goal_swap_shards(probes: dict[tuple, str], shards: list[str], out: str) -> pl.DataFrame:
    """Score every goal-swap shard of one backbone layer with every probe of that layer.

    ``probes`` maps (target, split, seed) to a probe ``.npz``; the result (written to ``out``) has one row
    per (probe, shard row) with the probe's keys, the shard path and :func:`goal_swap_scores` columns.
    """
    import pyarrow.parquet as pq

    from ..storage.atomic import atomic_outputs
    from ..storage.contracts import feature_identity
    from ..storage.identity import check_identity, config_sha, hash_of_identities, identity_metadata
    from . import load_probe

    records = {shard: feature_identity(shard, None, {"stage": "goal_swap"}) for shard in shards}
    loaded = {}  # probe keys -> probe, each checked against the layer its shards are of
    parts = []
    for shard in shards:
        table = parquet.read_frame(shard)
        meta = pq.read_schema(shard).metadata
        backbone, layer = meta[b"vlaprobe.backbone"].decode(), meta[b"vlaprobe.layer"].decode()
        for (target, split, seed), path in sorted(probes.items()):
            asked = {
                "backbone": backbone,
                "layer": layer,
                "target": target,
                "split": split,
                "seed": int(seed),
            }
            if (target, split, seed) not in loaded:
                loaded[(target, split, seed)] = load_probe(path, asked)
            probe = loaded[(target, split, seed)]
            check_identity(path, probe.identity, asked)
            scores = goal_swap_scores(table, probe)
            parts.append(
                scores.with_columns(
                    pl.lit(backbone).alias("backbone"),
                    pl.lit(layer).alias("layer"),
                    pl.lit(target).alias("target"),
                    pl.lit(split).alias("split"),
                    pl.lit(int(seed)).alias("seed"),
                    pl.lit(str(shard)).alias("shard"),
                )
            )
    result = pl.concat(parts)
    meta = identity_metadata(
        {
            "artifact": "goal_swap_scores",
            "shards_sha": hash_of_identities(list(records.values())),
            "probes": {"/".join(map(str, k)): config_sha(p.identity) for k, p in sorted(loaded.items())},
        }
    )
    with atomic_outputs({"out": out}) as tmp:
        parquet.write_table(result.to_arrow().replace_schema_metadata(meta), tmp["out"])
    return result
