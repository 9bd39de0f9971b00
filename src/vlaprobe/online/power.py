"""Power before compute: what a paired online design of a given size can detect, from a screening.

A screening is paired greedy and random units of a family's tasks (the physics-only ``regime`` measurement,
or an earlier online table). Its discordance q, the share of units where the two arms differ, is what a
paired test of a selector against random spends its evidence on. The model: an effect of d points of
success splits the discordance as p10 = (q + d) / 2 and p01 = (q - d) / 2, so that no effect above q is
possible; the power of the two-sided exact McNemar test is the binomial mixture over the number of discordant
units (``stats.mcnemar_power``), not a normal approximation.
"""

from __future__ import annotations

import polars as pl

from ..stats import mcnemar_mde, mcnemar_power

EFFECTS_PTS = (5, 10, 15, 20)  # effects the power table reports, in points of success rate
TARGET_POWER = 0.8
MODEL = (
    "Exact power of the two-sided exact McNemar test at alpha = 0.05: discordance q (share of paired units where "
    "greedy and random differ, from the screening), an effect of d points split as p10 = (q + d)/2, "
    "p01 = (q - d)/2; empty where d > q (no such effect within the discordance)."
)
UNIT = ["server", "episode_index"]


def discordance(pairs: pl.DataFrame, a: str = "greedy", b: str = "random") -> pl.DataFrame:
    """Per (family, task), and pooled per family as task ``all``: the paired units of strategies ``a`` and
    ``b`` (a unit is (server, episode_index); a screening without servers is one server), how many differ,
    and the discordance q. ``pairs`` has columns task, strategy, success, episode_index (and family, server)."""
    df = pairs
    if "family" not in df.columns:
        df = df.with_columns(pl.lit("screening").alias("family"))
    if "server" not in df.columns:
        df = df.with_columns(pl.lit("screen").alias("server"))
    keys = ["family", "task", *UNIT]
    wide = (
        df.filter(pl.col("strategy").is_in([a, b]))
        .select([*keys, "strategy", pl.col("success").cast(pl.Int8)])
        .pivot(on="strategy", index=keys, values="success")
    )
    if a not in wide.columns or b not in wide.columns:
        raise ValueError(
            f"the screening needs paired {a!r} and {b!r} units; it has {sorted(df['strategy'].unique())}"
        )
    wide = wide.drop_nulls([a, b]).with_columns((pl.col(a) != pl.col(b)).alias("differ"))
    per = wide.group_by("family", "task").agg(
        pl.len().alias("screened"), pl.col("differ").sum().alias("discordant")
    )
    pooled = wide.group_by("family").agg(
        pl.lit("all").alias("task"), pl.len().alias("screened"), pl.col("differ").sum().alias("discordant")
    )
    out = pl.concat([pooled.select(per.columns), per]).with_columns(
        (pl.col("discordant") / pl.col("screened")).alias("discordance")
    )
    return out.sort("family", pl.col("task") != "all", "task")


def units_for(
    effect: float, q: float, power: float = TARGET_POWER, alpha: float = 0.05, most: int = 20000
) -> int | None:
    """The smallest number of paired units whose exact McNemar test detects ``effect`` (a proportion) with
    ``power`` at discordance ``q``, found by doubling then bisection (the exact test's power saw-tooths a
    little in n, so a unit or two more may dip back below); None where the effect exceeds q or ``most``
    units do not reach it."""
    if effect <= 0 or effect > q:
        return None
    p10, p01 = (q + effect) / 2, (q - effect) / 2
    hi = 1
    while mcnemar_power(hi, p10, p01, alpha) < power:
        hi *= 2
        if hi > most:
            return None
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if mcnemar_power(mid, p10, p01, alpha) >= power else (mid, hi)
    return hi


def power_row(units: int, q: float, alpha: float = 0.05) -> dict[str, float | int | None]:
    """The power table's figures of one design: ``units`` planned paired units at discordance ``q``."""
    row: dict[str, float | int | None] = {}
    for e in EFFECTS_PTS:
        d = e / 100
        row[f"power_{e}"] = mcnemar_power(units, (q + d) / 2, (q - d) / 2, alpha) if 0 < d <= q else None
    mde = mcnemar_mde(units, q, TARGET_POWER, alpha) if q > 0 else None
    row["mde_80"] = None if mde is None else 100 * mde
    row["units_for_10"] = units_for(0.10, q, TARGET_POWER, alpha)
    return row


def power_table(screening: pl.DataFrame, planned: dict[str, int], alpha: float = 0.05) -> pl.DataFrame:
    """For each family and task of ``screening`` (greedy/random paired units), the planned paired units of the
    family (``planned``: family -> units per task; the pooled row plans them times the tasks) and what they can
    detect: the discordance seen, the exact power at effects of 5, 10, 15 and 20 points, the minimal detectable
    effect at 80% power (points), and the units per task needed for 80% power at 10 points."""
    rows = []
    seen = discordance(screening)
    n_tasks = seen.filter(pl.col("task") != "all").group_by("family").agg(pl.len().alias("n"))
    n_tasks = dict(zip(n_tasks["family"], n_tasks["n"], strict=True))
    for r in seen.iter_rows(named=True):
        if r["family"] not in planned:
            continue
        units = planned[r["family"]] * (n_tasks[r["family"]] if r["task"] == "all" else 1)
        q = float(r["discordance"])
        rows.append(
            {
                "family": r["family"],
                "task": r["task"],
                "units": units,
                "screened": r["screened"],
                "discordance": q,
                **power_row(units, q, alpha),
            }
        )
    schema = {
        "family": pl.String,
        "task": pl.String,
        "units": pl.Int64,
        "screened": pl.Int64,
        "discordance": pl.Float64,
        **{f"power_{e}": pl.Float64 for e in EFFECTS_PTS},
        "mde_80": pl.Float64,
        "units_for_10": pl.Int64,
    }
    return pl.DataFrame(rows, schema=schema)
