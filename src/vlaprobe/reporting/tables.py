"""The paper's tables from probe and control outputs, each written as CSV, Markdown and LaTeX.

Every number comes from files under ``results/`` (probe metrics JSON, prediction and goal-swap Parquet);
the builders here only group, average and order them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import polars as pl

from ..probes.shortcuts import goal_swap_summary, matched_pair_table
from ..storage import parquet


def format_cell(v, digits: int) -> str:
    """A table cell as text: floats to ``digits`` places, missing values as an en dash."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _latex_escape(s: str) -> str:
    for a, b in (
        ("\\", r"\textbackslash{}"),
        ("&", r"\&"),
        ("%", r"\%"),
        ("_", r"\_"),
        ("#", r"\#"),
        ("–", "--"),
    ):
        s = s.replace(a, b)
    return s


def write_table(df: pl.DataFrame, stem: str | Path, caption: str, digits: int = 4) -> list[Path]:
    """Write ``df`` as ``stem``.csv, .md (caption above a pipe table) and .tex (booktabs)."""
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    paths = [stem.with_suffix(".csv"), stem.with_suffix(".md"), stem.with_suffix(".tex")]
    df.write_csv(paths[0])
    rows = [[format_cell(v, digits) for v in r] for r in df.iter_rows()]
    md = [
        f"{caption}\n",
        "| " + " | ".join(df.columns) + " |",
        "|" + "|".join("---:" if df[c].dtype.is_numeric() else "---" for c in df.columns) + "|",
    ]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    paths[1].write_text("\n".join(md) + "\n")
    align = "".join("r" if df[c].dtype.is_numeric() else "l" for c in df.columns)
    tex = [
        r"\begin{table}[t]",
        r"\centering",
        rf"\begin{{tabular}}{{@{{}}{align}@{{}}}}",
        r"\toprule",
        " & ".join(_latex_escape(c) for c in df.columns) + r" \\",
        r"\midrule",
    ]
    tex += [" & ".join(_latex_escape(v) for v in r) + r" \\" for r in rows]
    tex += [r"\bottomrule", r"\end{tabular}", rf"\caption{{{_latex_escape(caption)}}}", r"\end{table}"]
    paths[2].write_text("\n".join(tex) + "\n")
    return paths


def read_metrics(paths: list[str]) -> pl.DataFrame:
    """One row per probe run from its metrics JSON: backbone, layer, target, split, seed and metrics."""
    from ..storage.identity import check_identity
    from ..storage.layout import parse_result

    recs = []
    for p in paths:
        try:
            m = json.loads(Path(p).read_text())
        except ValueError as exc:
            raise ValueError(f"{p}: not a probe's metrics.json ({exc})") from None
        claimed = {
            k: v for k, v in (parse_result("probe_output", p) or {}).items() if k not in ("kind", "ext")
        }
        check_identity(p, m, claimed, "is what its path names (metrics of another probe copied here?)")
        recs.append(
            {
                k: m.get(k)
                for k in (
                    "backbone",
                    "kind",
                    "layer",
                    "oracle",
                    "target",
                    "split",
                    "seed",
                    "alpha",
                    "r2",
                    "spearman",
                    "rmse",
                    "mae",
                    "n_train",
                    "n_test",
                )
            }
            | {"path": str(p)}
        )
    df = pl.DataFrame(recs, infer_schema_length=None)
    return df.with_columns(pl.col(c).cast(pl.Float64) for c in ("alpha", "r2", "spearman", "rmse", "mae"))


R2_UNSTABLE = (
    -1.0
)  # below this a held-out R² says the probe's inputs left the training range, not what it knows
UNSTABLE_NOTE = (
    "unstable: R² below -1 on the mean or a seed. Held-out inputs lie far outside the training "
    "spread (a feature nearly constant in the training rows, standardized by that tiny spread), so "
    "the number measures the feature's scaling, not what it encodes."
)


def unstable_r2(mean: float | None, worst_seed: float | None = None) -> bool:
    """Whether an R² (a seed mean and its worst seed) is flagged unstable in Table 1 and its plot."""
    vals = [v for v in (mean, worst_seed) if v is not None]
    return any(not math.isfinite(v) or v < R2_UNSTABLE for v in vals)


def representation_table(metrics: pl.DataFrame, target: str = "value_mc") -> pl.DataFrame:
    """Table 1: per feature family, the best layer by mean demo-split R² and by mean task-split R² (over
    seeds, with their standard deviation, worst seed and count), ordered by task-split R²; ``flags`` marks a
    split whose R² is unstable (``unstable_r2``)."""
    m = metrics.filter(pl.col("target") == target)
    if m.is_empty():
        raise ValueError(f"no probe runs with target {target!r}")
    agg = m.group_by("backbone", "kind", "oracle", "layer", "split").agg(
        pl.col("r2").mean().alias("r2"),
        pl.col("r2").std(ddof=0).alias("sd"),
        pl.col("r2").min().alias("worst"),
        pl.len().alias("seeds"),
    )
    out = []
    for (backbone, kind, oracle), rows in agg.group_by("backbone", "kind", "oracle", maintain_order=True):
        rec, flags = {"family": backbone + (" (oracle)" if oracle else ""), "kind": kind}, []
        for split in ("demo", "task"):
            s = rows.filter(pl.col("split") == split).sort("r2", descending=True, nulls_last=True)
            best = s.row(0, named=True) if s.height else None
            rec |= {
                f"{split}_best_layer": best["layer"] if best else None,
                f"{split}_r2": best["r2"] if best else None,
                f"{split}_r2_sd": best["sd"] if best else None,
                f"{split}_r2_worst_seed": best["worst"] if best else None,
                f"{split}_seeds": best["seeds"] if best else 0,
            }
            if best and unstable_r2(best["r2"], best["worst"]):
                flags.append(f"{split} unstable")
        out.append(rec | {"flags": ", ".join(flags) or None})
    return pl.DataFrame(out, infer_schema_length=None).sort(
        "task_r2", "demo_r2", descending=True, nulls_last=True
    )


def matched_pair_report(
    primary: pl.DataFrame,
    runs: dict[str, pl.DataFrame],
    min_gap: float = 0.2,
    seed: int = 0,
    rows: str = "test",
) -> tuple[pl.DataFrame, pl.DataFrame]:
    """Table 2 from prediction tables (``task``, ``t``, ``role``, ``label``, ``score``): the primary probe
    overall and per task, and the mean (min-max) over ``runs`` (seeds and layers). Returns the summary and
    the per-run long table."""

    def pick(df):
        return df if rows == "all" else df.filter(pl.col("role") == rows)

    prim = matched_pair_table(pick(primary), min_gap, seed)
    long = pl.concat(
        [
            matched_pair_table(pick(df), min_gap, seed)
            .filter(pl.col("task") == "all")
            .with_columns(pl.lit(name).alias("run"))
            for name, df in runs.items()
        ]
    )
    out = [
        {
            "probe_set": "primary probe",
            "scope": "overall",
            "pairs_or_runs": f"{prim['n_pairs'][0]} pairs",
            "pair_acc": prim["pair_acc"][0],
            "shuffle_acc": prim["shuffle_acc"][0],
            "gap": prim["gap"][0],
            "pair_acc_range": None,
            "shuffle_acc_range": None,
        }
    ]
    if long.height and long["n_pairs"].sum() > 0:
        out.append(
            {
                "probe_set": "seed/layer robustness",
                "scope": "overall",
                "pairs_or_runs": f"{long.height} runs x ~{int(long['n_pairs'].mean())} pairs",
                "pair_acc": long["pair_acc"].mean(),
                "shuffle_acc": long["shuffle_acc"].mean(),
                "gap": long["gap"].mean(),
                "pair_acc_range": f"{long['pair_acc'].min():.4f}-{long['pair_acc'].max():.4f}",
                "shuffle_acc_range": f"{long['shuffle_acc'].min():.4f}-{long['shuffle_acc'].max():.4f}",
            }
        )
    for r in prim.filter(pl.col("task") != "all").iter_rows(named=True):
        out.append(
            {
                "probe_set": "primary probe",
                "scope": r["task"],
                "pairs_or_runs": f"{r['n_pairs']} pairs",
                "pair_acc": r["pair_acc"],
                "shuffle_acc": r["shuffle_acc"],
                "gap": r["gap"],
                "pair_acc_range": None,
                "shuffle_acc_range": None,
            }
        )
    return pl.DataFrame(out, infer_schema_length=None), long


def goal_swap_tables(scores: pl.DataFrame) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The appendix goal-swap tables from per-row goal-swap scores of many probes (columns backbone,
    layer, target, split, seed, shard, plus :func:`vlaprobe.probes.shortcuts.goal_swap_scores`): one row per probe
    with runs (shards) and pairs, and the per-task breakdown."""
    keys = ["backbone", "layer", "target", "split", "seed"]
    runs = scores.group_by(keys).agg(pl.col("shard").n_unique().alias("runs"))
    summary = (
        goal_swap_summary(scores, keys)
        .join(runs, on=keys)
        .select(*keys, "runs", "pairs", "score_delta", "pos_frac", "feature_l2", "cosine")
    )
    per_task = goal_swap_summary(scores, [*keys, "task"])
    return summary.sort(keys), per_task.sort([*keys, "task"])


def write_representation_table(
    metrics_paths: list[str], stem: str, target: str = "value_mc", config_name: str = ""
) -> pl.DataFrame:
    table = representation_table(read_metrics(metrics_paths), target)
    write_table(
        table,
        stem,
        f"Offline {target} probing per feature family: best layer by demo-split and by "
        f"task-split held-out R² (mean over seeds, sd = seed spread), ordered by task-split "
        f"R²; worst seed = the lowest seed's R². Flags: {UNSTABLE_NOTE}"
        f"{(' Config: ' + config_name + '.') if config_name else ''}",
    )
    return table


def write_matched_pair_tables(
    primary: str,
    runs: dict[str, str],
    stem: str,
    runs_csv: str,
    min_gap: float = 0.2,
    seed: int = 0,
    rows: str = "test",
) -> pl.DataFrame:
    """Table 2 from prediction files: ``primary`` and ``runs`` (name -> predictions.parquet)."""
    summary, long = matched_pair_report(
        parquet.read_frame(primary), {k: parquet.read_frame(v) for k, v in runs.items()}, min_gap, seed, rows
    )
    write_table(
        summary,
        stem,
        f"Same-task, same-timestep matched pairs (label gap >= {min_gap}, {rows} rows): "
        f"pairwise ordering accuracy of the probe against the label-shuffle control.",
    )
    Path(runs_csv).parent.mkdir(parents=True, exist_ok=True)
    long.write_csv(runs_csv)
    return summary


def write_goal_swap_tables(score_paths: list[str], stem: str, tasks_stem: str) -> pl.DataFrame:
    scores = pl.concat([parquet.read_frame(p) for p in score_paths])
    summary, per_task = goal_swap_tables(scores)
    write_table(
        summary,
        stem,
        "Goal-swap diagnostics: probe score of each frame under its own instruction minus "
        "under another task's (score delta), fraction of pairs where the own goal scores "
        "higher, and feature movement. Vision-only backbones are the negative control.",
    )
    write_table(per_task, tasks_stem, "Goal-swap score delta per task (original minus swapped instruction).")
    return summary


def write_online_tables(
    episode_paths: list[str],
    stems: dict[str, str],
    strategies_csv: str,
    contrasts_csv: str,
    ceiling: float = 0.9,
    n_boot: int = 10000,
    probe_data: list[list[str]] | None = None,
    designs: list[str] = (),
) -> dict[str, pl.DataFrame]:
    """Table 3, the compute table and the task-regime table from online episode files (paired, checked).
    ``probe_data``: [family, task, difference] rows where a family's policy is not the probe's data policy;
    ``designs``: the families' declared design files (``online.design``)."""
    from ..online.design import read_design
    from ..online.merge import load_episodes

    mismatch = {(f, t): what for f, t, what in (probe_data or [])}
    declared = {d["family"]: d for d in map(read_design, designs)}
    tables = online_tables(
        load_episodes(episode_paths), ceiling=ceiling, n_boot=n_boot, probe_data=mismatch, designs=declared
    )
    write_table(
        tables["table3"],
        stems["table3"],
        "Online selection: successes/episodes (rate) per strategy, "
        "value minus random and minus greedy in points, exact McNemar p of value vs random on paired "
        "units, the minimal detectable effect of value vs random at 80% power at the table's own size and "
        "discordance (points; empty where no effect within the discordance reaches it), the family's declared "
        "primary contrast and the p of its declared test (empty where the family declares none: its "
        "contrasts are exploratory; contrasts.csv has every contrast's role and the Holm-adjusted p of the "
        "secondary ones), and the value/random wall-time ratio.",
    )
    write_table(
        tables["compute"],
        stems["compute"],
        "Compute of online selection: success rate and mean wall "
        "time per episode, wall-time ratios, extra minutes of compute per extra success over random, and "
        "where the value strategy's wall time goes (simulator, rendering, features, policy, scoring, the rest).",
    )
    write_table(
        tables["regime"],
        stems["regime"],
        f"Task regime: greedy success per task; ceiling = greedy "
        f"rate >= {ceiling}; probe_trained_on: whether the scoring probe's rollouts used this family's "
        f"policy settings.",
    )
    tables["strategies"].write_csv(strategies_csv)
    if tables["contrasts"].height:
        tables["contrasts"].write_csv(contrasts_csv)
    else:
        Path(contrasts_csv).write_text("")
    return tables


def write_diagnostic_table(
    paths: list[str], units: list[list[str]], stem: str, stopping: dict | None = None
) -> pl.DataFrame:
    """The scorer-diagnostic table from scored rescue tables (``paths``, one per [family, task] of ``units``);
    ``stopping``: the diagnostic's growth settings, which say what stopped each task's sample."""
    from ..online.diagnostic import diagnostic_summary

    table = diagnostic_summary(
        {(f, t): parquet.read_frame(p) for p, (f, t) in zip(paths, units, strict=True)}, stopping
    )
    write_table(
        table,
        stem,
        "Rescue and scorer diagnostic: where greedy fails, K candidates of each branched "
        "replan continued by the policy's greedy decode; replans with at least one rescuing candidate "
        "(beyond the first replan, and their recipe phases); on replans with mixed branch outcomes "
        "(task all: the family's tasks pooled), the mean AUC of the probe score against branch success with "
        "its 95% bootstrap interval over episodes (auc_lo-auc_hi) and the permutation test of it against "
        "0.5 (p_auc: scores shuffled within each replan), the probe's top-pick success, the candidates' mean "
        "success and their difference with its interval; stopped_by: what ended the task's sample (target: "
        "the mixed replans asked for, budget: the branches allowed, states: all states tried).",
    )
    return table


def time_split(row: dict | None) -> str | None:
    """Where a strategy's cost goes: the shares of its summed wall time in each of its episodes' timers (the
    policy, the simulator, rendering, features, scoring) and in the rest (resets, restores, bookkeeping), from
    one row of ``merge.strategy_table``."""
    wall = (row or {}).get("total_wall_s") or 0.0
    if wall <= 0:
        return None
    parts = {
        k[len("total_") : -len("_s")]: v
        for k, v in row.items()
        if k.startswith("total_") and k != "total_wall_s"
    }
    parts["other"] = wall - sum(parts.values())
    return ", ".join(f"{k} {100 * v / wall:.0f}%" for k, v in parts.items())


def _online_rate(k: int, n: int) -> str:
    return f"{k}/{n} ({100 * k / n:.1f}%)"


def declared_contrasts(design: dict) -> list[tuple[str, str]]:
    from ..online.design import contrasts

    return list(contrasts(design))


def mark_design(con: pl.DataFrame, designs: dict[str, dict]) -> pl.DataFrame:
    """Contrasts with their role in their family's declared design (primary, secondary, exploratory), the p
    of the declared test (``p_declared``: one-sided where the primary is declared ``greater``) and the Holm
    adjusted p of the secondary ones, per (family, task) across the declared secondary set."""
    from ..online.design import contrasts
    from ..stats import holm, mcnemar_exact_greater

    if not con.height:
        return con
    rows = []
    for r in con.iter_rows(named=True):
        design = designs.get(r["family"], {})
        role = contrasts(design).get((r["a"], r["b"]), "exploratory")
        one_sided = role == "primary" and design.get("alternative") == "greater"
        p = mcnemar_exact_greater(r["a_only"], r["b_only"]) if one_sided else r["mcnemar_p"]
        rows.append(
            {**r, "role": role, "alternative": "greater" if one_sided else "two-sided", "p_declared": p}
        )
    out = pl.DataFrame(rows).with_columns(pl.lit(None, pl.Float64).alias("p_holm"))
    secondary = out.with_row_index("i").filter(pl.col("role") == "secondary")
    if secondary.height:
        adjusted = {}
        for _, g in secondary.group_by("family", "task"):
            adjusted |= dict(zip(g["i"].to_list(), holm(g["p_declared"].to_numpy()).tolist(), strict=True))
        out = (
            out.with_row_index("i")
            .with_columns(
                pl.col("i").replace_strict(adjusted, default=None, return_dtype=pl.Float64).alias("p_holm")
            )
            .drop("i")
        )
    return out


def primary_cells(con: pl.DataFrame, family: str, task: str, design: dict | None) -> dict:
    """Table 3's columns of a family's declared primary contrast: its name and the p of its declared test."""
    if not design or not design.get("primary") or not con.height:
        return {"primary": None, "p_primary": None}
    a, b = design["primary"].split("-", 1)
    r = con.filter(
        (pl.col("family") == family) & (pl.col("task") == task) & (pl.col("a") == a) & (pl.col("b") == b)
    )
    name = f"{design['primary']} ({design.get('alternative', 'two-sided')})"
    return {"primary": name, "p_primary": r["p_declared"][0] if r.height else None}


def online_tables(
    df: pl.DataFrame,
    ceiling: float = 0.9,
    n_boot: int = 10000,
    seed: int = 0,
    probe_data: dict[tuple[str, str], str] | None = None,
    designs: dict[str, dict] | None = None,
) -> dict[str, pl.DataFrame]:
    """All merged tables: per strategy, contrasts, Table 3, compute and task regime. ``probe_data`` maps
    (family, task) to how the family's policy differs from the one the scoring probe was trained on
    (``config.probe_data_mismatches``); the regime table shows it. ``designs`` maps a family to its declared
    design (``online.design``): its contrasts are marked primary or secondary, the primary tested as declared
    (one- or two-sided), the secondary ones Holm-corrected together; every other contrast is exploratory."""
    from ..online.merge import contrast, strategy_table

    per = strategy_table(df)
    strategies = set(df["strategy"])
    pairs = [("value", other) for other in ("random", "greedy")]
    pairs += [(abl, "random") for abl in ("probe_only", "reward_only")]
    for design in (designs or {}).values():
        pairs += [ab for ab in declared_contrasts(design) if ab not in pairs]
    contrasts = [contrast(df, a, b, n_boot, seed) for a, b in pairs if {a, b} <= strategies]
    con = (
        pl.concat([c for c in contrasts if c.height]) if any(c.height for c in contrasts) else pl.DataFrame()
    )
    con = mark_design(con, designs or {})

    def row_of(family, task, strategy):
        r = per.filter(
            (pl.col("family") == family) & (pl.col("task") == task) & (pl.col("strategy") == strategy)
        )
        return r.row(0, named=True) if r.height else None

    def cell(family, task, strategy, key):
        r = row_of(family, task, strategy)
        return r[key] if r else None

    def con_cell(family, task, a, b, key):
        if not con.height:
            return None
        r = con.filter(
            (pl.col("family") == family) & (pl.col("task") == task) & (pl.col("a") == a) & (pl.col("b") == b)
        )
        return r[key][0] if r.height else None

    main, compute = [], []
    for family, task in per.select("family", "task").unique(maintain_order=True).iter_rows():
        first = per.filter((pl.col("family") == family) & (pl.col("task") == task)).row(0, named=True)
        # K and temperature: a K or temperature sweep is a set of families, told apart in these columns
        row = {"family": family, "task": task, "K": first["K"], "temperature": first["temperature"]}
        for s in ("greedy", "random", "value"):
            k, n = cell(family, task, s, "successes"), cell(family, task, s, "episodes")
            row[s] = _online_rate(k, n) if n else None
        wv, wr, wg = (cell(family, task, s, "mean_wall_s") for s in ("value", "random", "greedy"))
        row |= {
            "d_value_random_pts": con_cell(family, task, "value", "random", "diff_pts"),
            "d_value_greedy_pts": con_cell(family, task, "value", "greedy", "diff_pts"),
            "p_value_random": con_cell(family, task, "value", "random", "mcnemar_p"),
            "mde_value_random_pts": con_cell(family, task, "value", "random", "mde_80_pts"),
            **primary_cells(con, family, task, (designs or {}).get(family)),
            "wall_value_over_random": wv / wr if wv and wr else None,
        }
        main.append(row)
        extra = None
        kv, kr = cell(family, task, "value", "successes"), cell(family, task, "random", "successes")
        tv, tr = cell(family, task, "value", "total_wall_s"), cell(family, task, "random", "total_wall_s")
        if None not in (kv, kr, tv, tr) and kv > kr:
            extra = (tv - tr) / (kv - kr) / 60.0
        compute.append(
            {
                "family": family,
                "task": task,
                "n": cell(family, task, "greedy", "episodes") or cell(family, task, "value", "episodes"),
                **{
                    f"{s}": (
                        f"{100 * cell(family, task, s, 'rate'):.2f}%, "
                        f"{cell(family, task, s, 'mean_wall_s'):.1f}s"
                    )
                    if cell(family, task, s, "episodes")
                    else None
                    for s in ("greedy", "random", "value")
                },
                "wall_value_over_random": wv / wr if wv and wr else None,
                "wall_value_over_greedy": wv / wg if wv and wg else None,
                "extra_min_per_extra_success": extra,
                "value_time_split": time_split(row_of(family, task, "value")),
            }
        )
    regime = (
        per.filter((pl.col("strategy") == "greedy") & (pl.col("task") != "all"))
        .select("family", "task", "episodes", pl.col("rate").alias("greedy_rate"))
        .with_columns((pl.col("greedy_rate") >= ceiling).alias("ceiling"))
    )
    probe_data = probe_data or {}
    regime = regime.with_columns(
        pl.struct("family", "task")
        .map_elements(
            lambda r: probe_data.get((r["family"], r["task"]), "same policy"), return_dtype=pl.String
        )
        .alias("probe_trained_on")
    )
    return {
        "strategies": per,
        "contrasts": con,
        "table3": pl.DataFrame(main, infer_schema_length=None),
        "compute": pl.DataFrame(compute, infer_schema_length=None),
        "regime": regime,
    }


def write_power_table(screenings: list[str], planned: dict[str, int], stem: str | Path) -> pl.DataFrame:
    """The online power table (``online.power``) of the screenings' paired greedy/random units and each
    family's planned units per task, as CSV, Markdown and LaTeX at ``stem``."""
    from ..online.power import MODEL, power_table
    from ..storage import parquet

    screening = pl.concat([parquet.read_frame(p) for p in screenings], how="diagonal_relaxed")
    table = power_table(screening, planned)
    write_table(
        table,
        stem,
        "Power before compute, per online family and task: the planned paired units, the units screened and "
        "their discordance, the power at effects of 5, 10, 15 and 20 points, the minimal detectable effect at "
        f"80% power (points) and the paired units per task 80% power at 10 points needs. {MODEL}",
    )
    return table
