"""The scorer diagnostic: the online probe scores the stored end observations of the rescue branches, and
``scorer_diagnostic`` says how well it ranks them (AUC of the score against branch success, top pick
against the candidates' mean success) per (family, task) and pooled, with ``ranking_evidence``'s intervals
(a bootstrap over episodes) and its permutation test of the AUC against chance."""

from __future__ import annotations

import logging

import numpy as np
import polars as pl

from ..stats import auc, auc_permutation_test, cluster_bootstrap_ci
from ..storage import parquet
from ..storage.identity import config_sha, identity_metadata, identity_of

log = logging.getLogger(__name__)


def scorer_diagnostic(table: pl.DataFrame) -> pl.DataFrame:
    """How well the probe ranks a replan's candidates, from a scored ``rescue_table``: on replans whose branch
    outcomes are mixed, the AUC of the probe score against branch success (Mann-Whitney U / n1 n0; ties
    count half) and whether the probe's top pick succeeds, against the candidates' mean success. One row
    per such replan plus a pooled ``all`` row per task (the mean AUC, top-pick and mean success rates)."""
    rows = []
    for r in _mixed(table):
        y, s = np.asarray(r["outcomes"], bool), np.asarray(r["scores"], float)
        rows.append(
            {
                "task": r["task"],
                "init_index": r["init_index"],
                "replan": r["replan"],
                "phase": r["phase"],
                "K": len(y),
                "successes": int(y.sum()),
                "auc": auc(y, s),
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


def _mixed(table: pl.DataFrame) -> list[dict]:
    """The scored replans of a rescue table whose branch outcomes are mixed (some succeed, some fail)."""
    return [
        r
        for r in table.filter(pl.col("scores").is_not_null()).iter_rows(named=True)
        if 0 < sum(r["outcomes"]) < len(r["outcomes"])
    ]


# Fewer failed episodes than this leave the bootstrap's intervals out: resampling two or three clusters gives
# an interval far narrower than the truth (one cluster, none at all).
MIN_EPISODES_FOR_INTERVAL = 10


def ranking_evidence(table: pl.DataFrame, n_boot: int = 10000, seed: int = 0) -> dict:
    """How far the probe's ranking of a replan's candidates is from chance, over the mixed replans of a
    scored rescue table (one task's, or several tasks' stacked): the mean AUC with a 95% bootstrap interval
    and the permutation test of it against 0.5 (scores shuffled within each replan), and the top pick's
    success minus the candidates' mean success with its interval. The bootstrap resamples episodes, not
    replans: the replans of one failed episode share its states and are not independent; with fewer than
    ``MIN_EPISODES_FOR_INTERVAL`` episodes the intervals are left out (None)."""
    mixed = _mixed(table)
    out = {"mixed_replans": len(mixed), "episodes": len({(r["task"], r["episode_seed"]) for r in mixed})}
    keys = ("mean_auc", "auc_lo", "auc_hi", "p_auc", "top_pick_success", "mean_candidate_success")
    out |= dict.fromkeys(keys + ("top_minus_mean", "top_minus_mean_lo", "top_minus_mean_hi"))
    if not mixed:
        return out
    groups = [(np.asarray(r["outcomes"], bool), np.asarray(r["scores"], float)) for r in mixed]
    aucs = np.array([auc(y, s) for y, s in groups])
    top = np.array([float(y[int(np.argmax(s))]) for y, s in groups])
    mean = np.array([float(y.mean()) for y, _ in groups])
    episodes = [f"{r['task']}/{r['episode_seed']}" for r in mixed]
    out["mean_auc"], out["p_auc"] = float(aucs.mean()), auc_permutation_test(groups, n_boot, seed)
    out["top_pick_success"], out["mean_candidate_success"] = float(top.mean()), float(mean.mean())
    out["top_minus_mean"] = float((top - mean).mean())
    if out["episodes"] >= MIN_EPISODES_FOR_INTERVAL:
        out["auc_lo"], out["auc_hi"] = cluster_bootstrap_ci(aucs, episodes, n_boot, seed)
        out["top_minus_mean_lo"], out["top_minus_mean_hi"] = cluster_bootstrap_ci(
            top - mean, episodes, n_boot, seed
        )
    return out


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


def diagnostic_summary(
    tables: dict[tuple[str, str], pl.DataFrame], stopping: dict | None = None, n_boot: int = 10000
) -> pl.DataFrame:
    """One row per (family, task) of scored rescue tables and a pooled row per family (task ``all``):
    greedy failures, replans branched, the share with at least one rescuing candidate (and beyond the first
    replan), and on mixed replans ``ranking_evidence`` (the AUC of the probe score against branch success
    with its interval and test against chance, the top pick's success against the candidates' mean).
    ``stopping``: the diagnostic's growth settings (``online.diagnostic``: states, mixed_replans,
    budget_branches), from which each task's row says what stopped its sample (``stopped_by``)."""
    from .rescue import stop_reason

    rows: list[dict] = []
    by_family: dict[str, list[tuple[pl.DataFrame, str | None]]] = {}
    for (family, task), t in tables.items():
        branched = t.filter(pl.col("rescued").is_not_null())
        stopped = None
        if stopping is not None:
            mixed = branched.filter((pl.col("rescued") > 0) & (pl.col("rescued") < pl.col("K"))).height
            stopped = stop_reason(
                t["episode_seed"].n_unique(),
                mixed,
                int(branched["K"].sum() or 0),
                stopping["states"],
                stopping.get("mixed_replans"),
                stopping.get("budget_branches"),
            )
        by_family.setdefault(family, []).append((t, stopped))
        rows.append(_diagnostic_row(family, task, t, stopped, n_boot))
    for family, parts in by_family.items():
        if len(parts) > 1:
            reasons = [r for _, r in parts if r]
            stopped = ", ".join(f"{r} {reasons.count(r)}" for r in sorted(set(reasons))) or None
            rows.append(_diagnostic_row(family, "all", pl.concat([t for t, _ in parts]), stopped, n_boot))
    return pl.DataFrame(rows, infer_schema_length=None)


def _diagnostic_row(family: str, task: str, t: pl.DataFrame, stopped: str | None, n_boot: int) -> dict:
    branched = t.filter(pl.col("rescued").is_not_null())
    rescuing = branched.filter(pl.col("rescued") > 0)
    later = rescuing.filter(pl.col("replan") > 0)
    ev = ranking_evidence(t, n_boot=n_boot)
    return {
        "family": family,
        "task": task,
        "states": t.select(pl.struct("task", "episode_seed").n_unique()).item(),
        "greedy_failures": t.filter(~pl.col("greedy_success"))
        .select(pl.struct("task", "episode_seed"))
        .n_unique(),
        "replans_branched": branched.height,
        "K": int(t["K"][0]) if t.height else None,
        "replans_rescuing": rescuing.height,
        "later_replans_rescuing": later.height,
        "later_phases_rescuing": ", ".join(sorted(set(later["phase"].to_list()))),
        "mixed_replans": ev["mixed_replans"],
        "episodes_mixed": ev["episodes"],
        "mean_auc": ev["mean_auc"],
        "auc_lo": ev["auc_lo"],
        "auc_hi": ev["auc_hi"],
        "p_auc": ev["p_auc"],
        "top_pick_success": ev["top_pick_success"],
        "mean_candidate_success": ev["mean_candidate_success"],
        "top_minus_mean": ev["top_minus_mean"],
        "top_minus_mean_lo": ev["top_minus_mean_lo"],
        "top_minus_mean_hi": ev["top_minus_mean_hi"],
        "stopped_by": stopped,
    }
