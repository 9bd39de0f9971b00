"""The scorer diagnostic: the online probe scores the stored end observations of the rescue branches, and
``scorer_diagnostic`` says how well it ranks them (AUC of the score against branch success, top pick
against the candidates' mean success) per (family, task) and pooled."""

from __future__ import annotations

import logging

import numpy as np
import polars as pl

from ..storage import parquet
from ..storage.identity import config_sha, identity_metadata, identity_of

log = logging.getLogger(__name__)


def scorer_diagnostic(table: pl.DataFrame) -> pl.DataFrame:
    """How well the probe ranks a replan's candidates, from a scored ``rescue_table``: on replans whose branch
    outcomes are mixed, the AUC of the probe score against branch success (Mann-Whitney U / n1 n0; ties
    count half) and whether the probe's top pick succeeds, against the candidates' mean success. One row
    per such replan plus a pooled ``all`` row per task (the mean AUC, top-pick and mean success rates)."""
    from scipy.stats import mannwhitneyu

    rows = []
    for r in table.filter(pl.col("scores").is_not_null()).iter_rows(named=True):
        y, s = np.asarray(r["outcomes"], bool), np.asarray(r["scores"], float)
        if y.all() or not y.any():
            continue
        auc = float(mannwhitneyu(s[y], s[~y], alternative="two-sided").statistic) / (y.sum() * (~y).sum())
        rows.append(
            {
                "task": r["task"],
                "init_index": r["init_index"],
                "replan": r["replan"],
                "phase": r["phase"],
                "K": len(y),
                "successes": int(y.sum()),
                "auc": auc,
                "top_pick_success": bool(y[int(np.argmax(s))]),
                "mean_success": float(y.mean()),
            }
        )
    if not rows:
        return pl.DataFrame(
            schema={
                "task": pl.String,
                "init_index": pl.Int64,
                "replan": pl.Int64,
                "phase": pl.String,
                "K": pl.Int64,
                "successes": pl.Int64,
                "auc": pl.Float64,
                "top_pick_success": pl.Float64,
                "mean_success": pl.Float64,
            }
        )
    per = pl.DataFrame(rows).with_columns(pl.col("top_pick_success").cast(pl.Float64))
    pooled = (
        per.group_by("task", maintain_order=True)
        .agg(
            pl.len().alias("replans"),
            pl.col("successes").sum(),
            pl.col("auc").mean(),
            pl.col("top_pick_success").mean(),
            pl.col("mean_success").mean(),
        )
        .select(
            "task",
            pl.lit(None, pl.Int64).alias("init_index"),
            pl.col("replans").cast(pl.Int64).alias("replan"),
            pl.lit("all").alias("phase"),
            pl.lit(None, pl.Int64).alias("K"),
            pl.col("successes").cast(pl.Int64),
            "auc",
            "top_pick_success",
            "mean_success",
        )
    )
    return pl.concat(
        [per.with_columns(pl.col("K").cast(pl.Int64), pl.col("successes").cast(pl.Int64)), pooled],
        how="vertical_relaxed",
    )


def score_rescue_table(table: pl.DataFrame, ends, scorer) -> pl.DataFrame:
    """``table`` (an unscored ``rescue_table``) with each branched replan's ``scores``: its K stored end
    observations (``ends``, ``run_rescue_branches``' frame table) scored together, as the value strategy and
    ``rescue_table``'s own scorer score a replan's candidates, so the scores are theirs bit for bit."""
    cols = list(scorer.backbone.columns)
    missing = [c for c in cols if c not in ends.column_names]
    if missing:
        raise ValueError(
            f"the probe's backbone {scorer.backbone.spec.name!r} reads {missing}, which the stored "
            f"branch ends do not have"
        )
    groups: dict[tuple[int, int], list[int]] = {}
    for i, (s, r) in enumerate(
        zip(ends.column("episode_seed").to_pylist(), ends.column("replan").to_pylist())
    ):
        groups.setdefault((s, r), []).append(i)
    order = ends.column("candidate").to_pylist()
    scores = []
    for row in table.iter_rows(named=True):
        if row["replan"] is None or not row["K"]:
            scores.append(None)
            continue
        rows = sorted(groups.get((row["episode_seed"], row["replan"]), []), key=order.__getitem__)
        if len(rows) != row["K"]:
            raise ValueError(
                f"state {row['init_index']} replan {row['replan']}: {len(rows)} stored branch ends "
                f"for K = {row['K']}"
            )
        scores.append([float(v) for v in scorer.score_frames(ends.take(rows).select(cols))[0]])
    return table.with_columns(pl.Series("scores", scores, dtype=pl.List(pl.Float64)))


def run_scorer_diagnostic(
    settings: dict,
    probe_path: str,
    branches: str,
    ends: str,
    out: str,
    threads: int = 1,
    embeddings: str | None = None,
) -> pl.DataFrame:
    """One (family, task) scoring job: ``run_rescue_branches``' table (``branches``) with every branched
    replan's candidates scored by the probe (``settings``: the probe's backbone and layer, suite, task and
    camera) from their stored end observations (``ends``), as Parquet at ``out``: one row per (state,
    replan) with each branch's outcome and probe score. ``embeddings``: the scorer's stored instruction
    embeddings (``ProbeScorer``)."""
    from ..sim import get_task
    from ..storage.atomic import atomic_outputs
    from .scorer import ProbeScorer

    s = dict(settings)
    probe = s["probe"]
    scorer = ProbeScorer(
        probe["backbone"],
        probe["layer"],
        probe_path,
        s["suite"],
        s["task"],
        get_task(s["suite"], s["task"]).instruction,
        camera=s["camera"],
        threads=threads,
        embeddings=embeddings,
    )
    table = score_rescue_table(parquet.read_frame(branches), parquet.read_table(ends), scorer)
    branched = identity_of(parquet.schema(branches).metadata) or {}
    meta = identity_metadata(
        {
            "artifact": "scorer_diagnostic",
            "suite": s["suite"],
            "task": s["task"],
            "config_sha": config_sha(s),
            "branches_sha": branched.get("config_sha"),
            "probe": scorer.identity,
        }
    )
    with atomic_outputs({"out": out}) as tmp:
        parquet.write_table(table.to_arrow().replace_schema_metadata(meta), tmp["out"])
    return table


def diagnostic_summary(tables: dict[tuple[str, str], pl.DataFrame]) -> pl.DataFrame:
    """One row per (family, task) of scored rescue tables: greedy failures, replans branched, the share with
    at least one rescuing candidate (and beyond the first replan), and on mixed replans the mean AUC of the
    probe score against branch success, the probe's top-pick success and the candidates' mean success."""
    rows = []
    for (family, task), t in tables.items():
        branched = t.filter(pl.col("rescued").is_not_null())
        rescuing = branched.filter(pl.col("rescued") > 0)
        later = rescuing.filter(pl.col("replan") > 0)
        diag = scorer_diagnostic(t)
        pooled = diag.filter(pl.col("phase") == "all")
        p = pooled.row(0, named=True) if pooled.height else {}
        rows.append(
            {
                "family": family,
                "task": task,
                "states": t["init_index"].n_unique(),
                "greedy_failures": t.filter(~pl.col("greedy_success"))["init_index"].n_unique(),
                "replans_branched": branched.height,
                "K": int(t["K"][0]) if t.height else None,
                "replans_rescuing": rescuing.height,
                "later_replans_rescuing": later.height,
                "later_phases_rescuing": ", ".join(sorted(set(later["phase"].to_list()))),
                "mixed_replans": int(p.get("replan") or 0),
                "mean_auc": p.get("auc"),
                "top_pick_success": p.get("top_pick_success"),
                "mean_candidate_success": p.get("mean_success"),
            }
        )
    return pl.DataFrame(rows, infer_schema_length=None)
