"""Merge per-server online episodes into paired units: pairing checks, per-strategy rates and the paired
contrasts (exact McNemar, paired bootstrap, Fisher). The tables built from them live in ``vlaprobe.reporting.tables``.

Paired units are (family, server, task, episode_index). The merge refuses duplicated units, units
missing from one strategy, two units with one episode seed (identical episodes), and units whose episode
seeds, K or h differ across strategies: a paired statistic on unpaired data would be silently wrong.
"""

from __future__ import annotations

import polars as pl

from ..stats import fisher_exact, mcnemar_exact, mcnemar_mde, paired_bootstrap_ci, wilson_interval
from ..storage import parquet
from ..storage.layout import parse_result

UNIT = ["family", "server", "task", "episode_index"]


class MergeError(ValueError):
    """Online episodes that do not form clean paired units."""


def load_episodes(paths: list[str]) -> pl.DataFrame:
    """All episode records, checked for clean pairing."""
    if not paths:
        raise MergeError("no online episode files to merge")
    frames = []
    for p in paths:
        frame = parquet.read_frame(p)
        claimed = parse_result("online_episodes", p) or {}
        for key, want in claimed.items():  # every record is of the unit its path names
            got = sorted(set(map(str, frame[key].to_list()))) if key in frame.columns else []
            if got and got != [str(want)]:
                raise MergeError(
                    f"{p}: records of {key} {', '.join(got)}, but its path names {want!r} (a file of "
                    f"another job copied here?)"
                )
        frames.append(frame.with_columns(pl.lit(str(p)).alias("file")))
    df = pl.concat(frames, how="diagonal_relaxed")
    check_pairing(df)
    return df.drop("file")


def check_pairing(df: pl.DataFrame) -> None:
    dup = df.group_by([*UNIT, "strategy"]).agg(pl.len(), pl.col("file").unique()).filter(pl.col("len") > 1)
    if dup.height:
        r = dup.row(0, named=True)
        raise MergeError(
            f"duplicated paired unit {tuple(r[k] for k in UNIT)} for strategy {r['strategy']!r} "
            f"({r['len']} records, in {r['file']})"
        )
    for (family, task), g in df.group_by("family", "task"):
        strategies = sorted(set(g["strategy"]))
        units = {
            s: set(g.filter(pl.col("strategy") == s).select("server", "episode_index").iter_rows())
            for s in strategies
        }
        ref = set.union(*units.values())
        for s, u in units.items():
            if u != ref:
                missing = sorted(ref - u)[:5]
                raise MergeError(
                    f"family {family!r}, task {task!r}: strategy {s!r} lacks paired units "
                    f"(server, episode) {missing}"
                )
    twins = (
        df.group_by("family", "task", "strategy", "episode_seed")
        .agg(pl.struct("server", "episode_index").unique().alias("units"))
        .filter(pl.col("units").list.len() > 1)
    )
    if twins.height:
        r = twins.row(0, named=True)
        raise MergeError(
            f"family {r['family']!r}, task {r['task']!r}: paired units {r['units'][:2]} share episode "
            f"seed {r['episode_seed']}: identical episodes are not independent units (servers with one seed?)"
        )
    for col, what in (
        ("episode_seed", "episode seeds"),
        ("K", "candidate counts K"),
        ("h", "prefix lengths h"),
        ("render_quality", "render qualities"),
        ("observation_timing", "observation timings"),
    ):
        if col not in df.columns:
            continue
        bad = df.group_by(UNIT).agg(pl.col(col).n_unique().alias("n")).filter(pl.col("n") > 1)
        if bad.height:
            raise MergeError(
                f"{what} differ across strategies for paired unit "
                f"{tuple(bad.row(0, named=True)[k] for k in UNIT)}"
            )


def strategy_table(df: pl.DataFrame) -> pl.DataFrame:
    """Per (family, task, strategy), with a pooled "all" task per family: successes, episodes, rate,
    Wilson 95% interval, mean steps, mean and total wall time per episode, and the total of each of the
    episode table's timers (``total_sim_s`` for ``sim_s``, in the table's order)."""
    pooled = df.with_columns(pl.lit("all").alias("task"))
    timers = [c for c in df.columns if c.endswith("_s") and c != "wall_s"]
    rows = []
    for (family, task, strategy), g in pl.concat([df, pooled]).group_by(
        "family", "task", "strategy", maintain_order=True
    ):
        k, n = int(g["success"].sum()), g.height
        lo, hi = wilson_interval(k, n)
        temps = g["temperature"].unique()  # pooled over tasks of different regimes: NaN (no one temperature)
        rows.append(
            {
                "family": family,
                "task": task,
                "strategy": strategy,
                "K": int(g["K"][0]),
                "temperature": float(temps[0]) if len(temps) == 1 else float("nan"),
                "successes": k,
                "episodes": n,
                "rate": k / n,
                "wilson_lo": lo,
                "wilson_hi": hi,
                "mean_steps": float(g["steps"].mean()),
                "mean_wall_s": float(g["wall_s"].mean()),
                "total_wall_s": float(g["wall_s"].sum()),
                **{f"total_{c}": float(g[c].sum()) for c in timers},
            }
        )
    return pl.DataFrame(rows).sort("family", "task", "strategy")


def _mde_pts(units: int, discordance: float) -> float | None:
    """The minimal detectable effect (points) of a paired design at its own size and discordance: None where
    no effect within the discordance reaches 80% power (``stats.mcnemar_mde``)."""
    mde = mcnemar_mde(units, discordance) if units and discordance > 0 else None
    return None if mde is None else 100 * mde


def contrast(df: pl.DataFrame, a: str, b: str, n_boot: int = 10000, seed: int = 0) -> pl.DataFrame:
    """Strategy ``a`` against ``b`` on paired units, per (family, task) and pooled per family: difference
    in points, exact McNemar p on the discordant pairs, paired bootstrap 95% CI, Fisher exact p, and the
    minimal detectable effect at 80% power of the design at its own size and observed discordance."""
    rows = []
    sub = df.filter(pl.col("strategy").is_in([a, b])).with_columns(pl.col("task").alias("unit_task"))
    pooled = sub.with_columns(pl.lit("all").alias("task"))
    for (family, task), g in pl.concat([sub, pooled]).group_by("family", "task", maintain_order=True):
        if set(g["strategy"]) != {a, b}:
            continue
        wide = g.pivot(
            on="strategy",
            index=["server", "unit_task", "episode_index"],
            values="success",
            aggregate_function="first",
        )
        xa, xb = wide[a].cast(pl.Int8).to_numpy(), wide[b].cast(pl.Int8).to_numpy()
        n = len(xa)
        only_a, only_b = int(((xa == 1) & (xb == 0)).sum()), int(((xa == 0) & (xb == 1)).sum())
        lo, hi = paired_bootstrap_ci(xa, xb, n_boot=n_boot, seed=seed)
        rows.append(
            {
                "family": family,
                "task": task,
                "a": a,
                "b": b,
                "pairs": n,
                "diff_pts": 100 * (xa.mean() - xb.mean()),
                "boot_lo_pts": 100 * lo,
                "boot_hi_pts": 100 * hi,
                "a_only": only_a,
                "b_only": only_b,
                "mcnemar_p": mcnemar_exact(only_a, only_b),
                "fisher_p": fisher_exact(int(xa.sum()), n, int(xb.sum()), n),
                "mde_80_pts": _mde_pts(n, (only_a + only_b) / n),
            }
        )
    # the MDE is None where no effect reaches 80%: typed, so that contrasts without one still stack with others
    return pl.DataFrame(rows, schema_overrides={"mde_80_pts": pl.Float64}) if rows else pl.DataFrame()
