"""Report figures: matplotlib SVGs drawn from the run's tables, each carrying the numbers it draws.

Every figure function returns ``(figure, data)``: ``data`` holds exactly the plotted values (one row per
bar or point). ``save_plot`` writes the SVG with text kept as text, every bar labelled with its value, and
``data`` embedded as JSON in the SVG's metadata, so ``plot_data(svg)`` reads back what a reader sees.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import polars as pl  # noqa: E402

from ..storage import parquet

STRATEGY_ORDER = ("greedy", "random", "value", "probe_only", "reward_only")
R2_FLOOR = -1.0  # bars below this are drawn to the floor and labelled with their real value


def _label(v: float | None, digits: int = 3) -> str:
    """A bar or point label: ``digits`` places, 3 significant digits past 1e3, n/a when missing."""
    if v is None or not np.isfinite(v):
        return "n/a"
    return f"{v:.{digits}f}" if abs(v) < 1e3 else f"{v:.3g}"


def _label_bars(ax, bars, values, digits: int = 3) -> None:
    for bar, v in zip(bars, values):
        y = bar.get_y() + bar.get_height()
        ax.annotate(
            _label(v, digits),
            (bar.get_x() + bar.get_width() / 2, y),
            xytext=(0, 2),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=7,
            rotation=90,
        )


def _empty(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this run", ha="center", va="center", transform=ax.transAxes)
    ax.set_axis_off()


def _grouped_bars(n_groups: int, n_series: int):
    """Layout of a grouped bar chart: group centres, bar width, and each series' offset from the centre."""
    w = 0.8 / max(1, n_series)
    return np.arange(n_groups), w, [(i - (n_series - 1) / 2) * w for i in range(n_series)]


def _bar_figure(n_bars: int, data: pl.DataFrame, what: str):
    """One axes wide enough for ``n_bars`` bars; ``None`` for the axes when ``data`` is empty (drawn as
    an explicit "no ... in this run")."""
    fig, ax = plt.subplots(figsize=(max(6.0, 0.6 * n_bars + 2), 4.2))
    if data.is_empty():
        _empty(ax, what)
        return fig, None
    return fig, ax


def save_plot(fig, data: pl.DataFrame, path: str | Path) -> Path:
    """Write ``fig`` as SVG (fonts as text) with ``data`` as JSON in its metadata; close the figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = json.dumps({"columns": data.columns, "rows": data.rows()}, default=str)
    with plt.rc_context({"svg.fonttype": "none", "svg.hashsalt": "vlaprobe"}):
        fig.savefig(
            path,
            format="svg",
            bbox_inches="tight",
            metadata={"Description": payload, "Date": None, "Creator": "vlaprobe"},
        )
    plt.close(fig)
    return path


def plot_data(path: str | Path) -> pl.DataFrame:
    """The plotted numbers embedded in an SVG written by ``save_plot``."""
    ns = {"dc": "http://purl.org/dc/elements/1.1/"}
    node = ET.parse(path).getroot().find(".//dc:description", ns)
    if node is None or not node.text:
        raise ValueError(
            f"{path}: no plot data in the SVG metadata (not written by vlaprobe.reporting.plots.save_plot?)"
        )
    d = json.loads(node.text)
    return pl.DataFrame(d["rows"], schema=d["columns"], orient="row", infer_schema_length=None)


def representation_figure(rep: pl.DataFrame):
    """Table 1 as bars: R² of each feature family's best layer on the demo and task splits, error bars
    one standard deviation over probe seeds."""
    from .tables import unstable_r2

    rows = []
    for r in rep.iter_rows(named=True):
        for split in ("demo", "task"):
            if r[f"{split}_r2"] is not None:
                rows.append(
                    {
                        "family": r["family"],
                        "split": split,
                        "layer": r[f"{split}_best_layer"],
                        "r2": r[f"{split}_r2"],
                        "sd": r[f"{split}_r2_sd"] or 0.0,
                        "seeds": r[f"{split}_seeds"],
                        "unstable": unstable_r2(r[f"{split}_r2"], r.get(f"{split}_r2_worst_seed")),
                    }
                )
    data = pl.DataFrame(
        rows,
        schema={
            "family": pl.String,
            "split": pl.String,
            "layer": pl.String,
            "r2": pl.Float64,
            "sd": pl.Float64,
            "seeds": pl.Int64,
            "unstable": pl.Boolean,
        },
    )
    families = list(dict.fromkeys(data["family"]))
    fig, ax = _bar_figure(2 * len(families), data, "probe results")
    if ax is None:
        return fig, data
    x, w, offsets = _grouped_bars(len(families), 2)
    for split, off in zip(("demo", "task"), offsets):
        s = {r["family"]: r for r in data.filter(pl.col("split") == split).iter_rows(named=True)}
        vals = [s[f]["r2"] if f in s else np.nan for f in families]
        sds = [s[f]["sd"] if f in s else 0.0 for f in families]
        shown = [max(v, R2_FLOOR) if np.isfinite(v) else 0.0 for v in vals]
        sds = [sd if np.isfinite(v) and v > R2_FLOOR else 0.0 for v, sd in zip(vals, sds)]  # clipped: no bar
        bars = ax.bar(
            x + off, shown, w, yerr=sds, capsize=2, label=f"{split} split", error_kw={"elinewidth": 0.8}
        )
        _label_bars(ax, bars, vals)
        for bar, f in zip(bars, families):
            if f in s and s[f]["unstable"]:
                bar.set_hatch("//")
                ax.annotate(
                    "unstable",
                    (bar.get_x() + bar.get_width() / 2, 0.02),
                    ha="center",
                    va="bottom",
                    fontsize=6,
                    rotation=90,
                    color="tab:red",
                )
    ax.axhline(0, color="black", lw=0.6)
    ax.set_xticks(x, families, rotation=30, ha="right")
    ax.set_ylabel("held-out R² (mean over seeds)")
    ax.set_ylim(max(R2_FLOOR, min(-0.1, float(np.nanmin(data["r2"])) - 0.1)) - 0.05, 1.05)
    ax.set_title("Value-probe R² per feature family (best layer; hatched: unstable, R² < -1)")
    ax.legend(fontsize=8)
    return fig, data


def layers_figure(metrics: pl.DataFrame, layer_order: dict[str, list[str]], target: str = "value_mc"):
    """R² against layer (config order) for every family probed at more than one layer, per split,
    mean over seeds with a one-sd band."""
    m = metrics.filter(pl.col("target") == target)
    multi = [
        b for b, layers in layer_order.items() if m.filter(pl.col("backbone") == b)["layer"].n_unique() > 1
    ]
    agg = (
        m.filter(pl.col("backbone").is_in(multi))
        .group_by("backbone", "layer", "split")
        .agg(
            pl.col("r2").mean().alias("r2"),
            pl.col("r2").std(ddof=0).fill_null(0.0).alias("sd"),
            pl.len().alias("seeds"),
        )
    )
    index = {(b, layer): i for b in multi for i, layer in enumerate(layer_order[b])}
    data = (
        (
            agg.with_columns(
                pl.struct("backbone", "layer")
                .map_elements(lambda s: index[(s["backbone"], s["layer"])], return_dtype=pl.Int64)
                .alias("layer_index")
            ).sort("backbone", "split", "layer_index")
        )
        if multi
        else pl.DataFrame(
            schema={
                "backbone": pl.String,
                "layer": pl.String,
                "split": pl.String,
                "r2": pl.Float64,
                "sd": pl.Float64,
                "seeds": pl.UInt32,
                "layer_index": pl.Int64,
            }
        )
    )
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    if data.is_empty():
        for ax in axes:
            _empty(ax, "family probed at several layers")
        return fig, data
    for ax, split in zip(axes, ("demo", "task")):
        for b in multi:
            s = data.filter((pl.col("backbone") == b) & (pl.col("split") == split))
            if s.is_empty():
                continue
            xi, y, sd = s["layer_index"].to_numpy(), s["r2"].to_numpy(), s["sd"].to_numpy()
            ax.plot(xi, y, marker="o", label=b)
            ax.fill_between(xi, y - sd, y + sd, alpha=0.2)
            for xx, yy, name in zip(xi, y, s["layer"]):
                ax.annotate(
                    f"{name}: {_label(yy)}", (xx, yy), xytext=(3, 3), textcoords="offset points", fontsize=7
                )
        ax.axhline(0, color="black", lw=0.6)
        ax.set_title(f"{split} split")
        ax.set_xlabel("layer (config order)")
    axes[0].set_ylabel("held-out R² (mean over seeds)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Value-probe R² across layers")
    return fig, data


def matched_pairs_figure(pairs: pl.DataFrame):
    """Table 2 per task: the primary probe's matched-pair accuracy beside the label-shuffle control."""
    data = pairs.filter((pl.col("probe_set") == "primary probe") & (pl.col("scope") != "overall")).select(
        pl.col("scope").alias("task"), "pairs_or_runs", "pair_acc", "shuffle_acc"
    )
    overall = pairs.filter((pl.col("probe_set") == "primary probe") & (pl.col("scope") == "overall"))
    data = pl.concat(
        [data, overall.select(pl.lit("all tasks").alias("task"), "pairs_or_runs", "pair_acc", "shuffle_acc")]
    )
    fig, ax = _bar_figure(2 * data.height, data, "matched pairs")
    if ax is None:
        return fig, data
    x, w, offsets = _grouped_bars(data.height, 2)
    for (col, name), off in zip((("pair_acc", "probe"), ("shuffle_acc", "label shuffle")), offsets):
        vals = data[col].to_list()
        _label_bars(ax, ax.bar(x + off, vals, w, label=name), vals)
    ax.axhline(0.5, color="black", lw=0.6, ls="--")
    ax.set_xticks(
        x,
        [f"{t}\n({n})" for t, n in zip(data["task"], data["pairs_or_runs"])],
        rotation=30,
        ha="right",
        fontsize=7,
    )
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("pairwise accuracy")
    ax.set_title("Same-task same-timestep matched pairs: probe vs shuffle control")
    ax.legend(fontsize=8)
    return fig, data


def goal_swap_figure(tasks: pl.DataFrame):
    """Goal-swap diagnostics per task: mean probe-score change under a swapped instruction, per probed
    backbone layer (mean over probe seeds)."""
    data = (
        tasks.group_by("backbone", "layer", "task")
        .agg(
            pl.col("score_delta").mean(),
            pl.col("pos_frac").mean(),
            pl.col("pairs").sum(),
            pl.len().alias("probes"),
        )
        .with_columns((pl.col("backbone") + "/" + pl.col("layer")).alias("probe"))
        .sort("probe", "task")
    )
    task_names = sorted(set(data["task"]))
    probes = list(dict.fromkeys(data["probe"]))
    fig, ax = _bar_figure(len(task_names) * len(probes), data, "goal-swap scores")
    if ax is None:
        return fig, data
    x, w, offsets = _grouped_bars(len(task_names), len(probes))
    for p, off in zip(probes, offsets):
        s = {r["task"]: r["score_delta"] for r in data.filter(pl.col("probe") == p).iter_rows(named=True)}
        vals = [s.get(t, np.nan) for t in task_names]
        _label_bars(ax, ax.bar(x + off, np.nan_to_num(vals), w, label=p), vals)
    ax.axhline(0, color="black", lw=0.6)
    ax.set_xticks(x, task_names, rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("mean score change (swapped - original)")
    ax.set_title("Goal swap: probe score change per task")
    ax.legend(fontsize=7)
    return fig, data


def _strategies(df: pl.DataFrame) -> list[str]:
    present = set(df["strategy"])
    return [s for s in STRATEGY_ORDER if s in present] + sorted(present - set(STRATEGY_ORDER))


def online_success_figure(strategies: pl.DataFrame):
    """Online success per strategy and task with Wilson 95% intervals, one group per (family, task);
    "all" is the family's pooled aggregate."""
    data = strategies.select(
        "family", "task", "strategy", "K", "successes", "episodes", "rate", "wilson_lo", "wilson_hi"
    )
    groups = list(dict.fromkeys(zip(data["family"], data["task"])))
    names = _strategies(data) if data.height else []
    fig, ax = _bar_figure(len(groups) * len(names), data, "online episodes")
    if ax is None:
        return fig, data
    x, w, offsets = _grouped_bars(len(groups), len(names))
    for name, off in zip(names, offsets):
        s = {
            (r["family"], r["task"]): r for r in data.filter(pl.col("strategy") == name).iter_rows(named=True)
        }
        rate = np.array([s[g]["rate"] if g in s else np.nan for g in groups])
        lo = np.array([s[g]["wilson_lo"] if g in s else np.nan for g in groups])
        hi = np.array([s[g]["wilson_hi"] if g in s else np.nan for g in groups])
        bars = ax.bar(
            x + off,
            np.nan_to_num(rate),
            w,
            label=name,
            yerr=np.nan_to_num([rate - lo, hi - rate]),
            capsize=2,
            error_kw={"elinewidth": 0.8},
        )
        for bar, g in zip(bars, groups):
            if g in s:
                ax.annotate(
                    f"{s[g]['successes']}/{s[g]['episodes']}",
                    (bar.get_x() + bar.get_width() / 2, 0.01),
                    ha="center",
                    va="bottom",
                    fontsize=7,
                    rotation=90,
                )
    ax.set_xticks(x, [f"{f}\n{t}" for f, t in groups], rotation=30, ha="right", fontsize=7)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate (Wilson 95% CI)")
    ax.set_title("Online best-of-K selection: success per strategy")
    ax.legend(fontsize=8)
    return fig, data


def online_compute_figure(strategies: pl.DataFrame, compute: pl.DataFrame):
    """Compute accounting: mean wall time per episode per strategy (log scale) and the extra minutes of
    value-guided compute per extra success over random (n/a where value gains no success)."""
    walls = strategies.select("family", "task", "strategy", "episodes", "mean_wall_s")
    extra = compute.select("family", "task", "wall_value_over_random", "extra_min_per_extra_success")
    data = walls.join(extra, on=["family", "task"], how="left")
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    if data.is_empty():
        _empty(ax, "online episodes")
        _empty(ax2, "online episodes")
        return fig, data
    groups = list(dict.fromkeys(zip(walls["family"], walls["task"])))
    names = _strategies(walls)
    x, w, offsets = _grouped_bars(len(groups), len(names))
    for name, off in zip(names, offsets):
        s = {
            (r["family"], r["task"]): r["mean_wall_s"]
            for r in walls.filter(pl.col("strategy") == name).iter_rows(named=True)
        }
        vals = [s.get(g, np.nan) for g in groups]
        _label_bars(ax, ax.bar(x + off, np.nan_to_num(vals), w, label=name), vals, 1)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{f}\n{t}" for f, t in groups], rotation=30, ha="right", fontsize=7)
    ax.set_ylabel("mean wall time per episode (s)")
    ax.set_title("Wall time per episode")
    ax.legend(fontsize=8)
    e = {(r["family"], r["task"]): r["extra_min_per_extra_success"] for r in extra.iter_rows(named=True)}
    vals = [e.get(g) for g in groups]
    bars = ax2.bar(x, [v if v is not None and np.isfinite(v) else 0.0 for v in vals], 0.6, color="tab:green")
    _label_bars(ax2, bars, [np.nan if v is None else v for v in vals], 2)
    ax2.set_xticks(x, [f"{f}\n{t}" for f, t in groups], rotation=30, ha="right", fontsize=7)
    ax2.set_ylabel("extra minutes per extra success (value vs random)")
    ax2.set_title("Compute per extra success")
    return fig, data


def scorer_diagnostic_figure(table: pl.DataFrame):
    """The scorer diagnostic per (family, task): mean AUC of the probe score against branch success on mixed
    replans with its 95% interval, and the probe's top-pick success beside the candidates' mean success
    (chance level)."""
    cols = ["family", "task", "mixed_replans", "mean_auc", "top_pick_success", "mean_candidate_success"]
    data = table.select(cols + [c for c in ("auc_lo", "auc_hi") if c in table.columns])
    fig, ax = _bar_figure(3 * data.height, data, "diagnosed tasks")
    if ax is None:
        return fig, data
    series = (
        ("mean_auc", "AUC (score vs branch success)"),
        ("top_pick_success", "probe's top pick succeeds"),
        ("mean_candidate_success", "mean candidate success"),
    )
    x, w, offsets = _grouped_bars(data.height, len(series))
    for (col, label), off in zip(series, offsets):
        vals = [np.nan if v is None else v for v in data[col].to_list()]
        _label_bars(ax, ax.bar(x + off, np.nan_to_num(vals), w, label=label), vals, 2)
        if col == "mean_auc" and "auc_lo" in data.columns:
            lo, hi = (
                np.array([np.nan if v is None else v for v in data[c]], float) for c in ("auc_lo", "auc_hi")
            )
            ax.errorbar(
                x + off, np.nan_to_num(vals), yerr=[vals - lo, hi - vals], fmt="none", ecolor="k", lw=0.8
            )
    ax.axhline(0.5, color="grey", lw=0.6, ls="--")
    ax.set_xticks(
        x,
        [
            f"{f}\n{t}\n({n} mixed replans)"
            for f, t, n in zip(data["family"], data["task"], data["mixed_replans"])
        ],
        rotation=30,
        ha="right",
        fontsize=7,
    )
    ax.set_ylim(0, 1.1)
    ax.set_title("Scorer diagnostic on rescue branches")
    ax.legend(fontsize=8)
    return fig, data


def value_curves_figure(predictions: pl.DataFrame, title: str = "primary probe"):
    """A probe's predicted value against t along its held-out episodes, one panel per task: successes
    green, failures red, the Monte-Carlo target dashed in the same colour. An episode succeeded when its
    last frame's target is positive (value_mc is gamma**(T-1-t) on success, 0 on failure)."""
    test = predictions.filter(pl.col("role") == "test").sort("task", "episode_id", "t")
    outcome = test.group_by("episode_id").agg(pl.col("label").sort_by("t").last().gt(0).alias("success"))
    data = (
        test.join(outcome, on="episode_id")
        .select("task", "episode_id", "success", "t", "label", "score")
        .sort("task", "episode_id", "t")
    )
    tasks = list(dict.fromkeys(data["task"]))
    cols = min(5, max(1, len(tasks)))
    rows = max(1, -(-len(tasks) // cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(3.0 * cols, 2.4 * rows + 0.6), squeeze=False, sharey=True, layout="constrained"
    )
    if data.is_empty():
        _empty(axes[0][0], "held-out episodes")
        return fig, data
    for ax, task in zip(axes.flat, tasks):
        part = data.filter(pl.col("task") == task)
        wins = part.filter(pl.col("success"))["episode_id"].n_unique()
        for (eid,), ep in part.group_by("episode_id", maintain_order=True):
            colour = "tab:green" if ep["success"][0] else "tab:red"
            ax.plot(ep["t"], ep["score"], color=colour, lw=0.9, alpha=0.85)
            ax.plot(ep["t"], ep["label"], color=colour, lw=0.7, ls="--", alpha=0.6)
        ax.set_title(
            f"{task.replace('_', ' ')}\n{wins}/{part['episode_id'].n_unique()} held-out successes", fontsize=7
        )
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.set_axis_off()
    fig.supxlabel("t (step)", fontsize=8)
    fig.supylabel("predicted value (solid), MC target (dashed)", fontsize=8)
    fig.suptitle(f"Value along held-out episodes: {title} (green: success, red: failure)", fontsize=9)
    return fig, data


def _figure_from_files(name: str, inputs: dict[str, list[str]], layer_order: dict[str, list[str]] | None):
    from .tables import read_metrics

    csv = lambda key: pl.read_csv(inputs[key][0])  # noqa: E731
    if name == "representation":
        return representation_figure(csv("table"))
    if name == "probe_layers":
        return layers_figure(read_metrics(inputs["metrics"]), layer_order or {})
    if name == "matched_pairs":
        return matched_pairs_figure(csv("table"))
    if name == "goal_swap":
        return goal_swap_figure(csv("table"))
    if name == "online_success":
        return online_success_figure(csv("strategies"))
    if name == "online_compute":
        return online_compute_figure(csv("strategies"), csv("table"))
    if name == "scorer_diagnostic":
        return scorer_diagnostic_figure(csv("table"))
    if name == "value_curves":
        return value_curves_figure(parquet.read_frame(inputs["predictions"][0]))
    raise ValueError(f"unknown plot {name!r}; known: {', '.join(PLOTS)}")


PLOTS = (
    "representation",
    "probe_layers",
    "matched_pairs",
    "goal_swap",
    "online_success",
    "online_compute",
    "scorer_diagnostic",
    "value_curves",
)


def write_plot(
    name: str, inputs: dict[str, list[str]], out: str | Path, layer_order: dict[str, list[str]] | None = None
) -> pl.DataFrame:
    """Draw plot ``name`` from its table files (``inputs``: role -> paths) into the SVG ``out``; returns
    the plotted data."""
    fig, data = _figure_from_files(name, inputs, layer_order)
    save_plot(fig, data, out)
    return data
