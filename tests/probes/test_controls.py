"""Matched pairs and goal swaps against brute-force definitions; the table builders and writers."""

from __future__ import annotations

import itertools
import json

import numpy as np
import polars as pl
import pytest

from vlaprobe.controls import goal_swap_scores, goal_swap_summary, matched_pair_accuracy, matched_pair_table
from vlaprobe.probes import RidgeProbe
from vlaprobe.reporting.tables import read_metrics, representation_table, write_table

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def brute_force(df: pl.DataFrame, min_gap: float):
    correct = []
    for (_, _), g in df.group_by("task", "t"):
        for a, b in itertools.combinations(g.iter_rows(named=True), 2):
            lo, hi = sorted((a, b), key=lambda r: r["label"])
            if hi["label"] - lo["label"] >= min_gap:
                correct.append(
                    1.0 if hi["score"] > lo["score"] else 0.5 if hi["score"] == lo["score"] else 0.0
                )
    return np.array(correct)


def pair_frame(seed, n=600, noise=0.3):
    rng = np.random.default_rng(seed)
    label = rng.choice([0.0, 0.3, 0.7, 0.95, 1.0], n)
    score = np.round(label + noise * rng.standard_normal(n), 1)  # rounding makes ties
    return pl.DataFrame(
        {"task": rng.choice(["a", "b", "c"], n), "t": rng.integers(0, 8, n), "label": label, "score": score}
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_matched_pairs_equal_the_brute_force_definition(seed):
    df = pair_frame(seed)
    want = brute_force(df, 0.2)
    got = matched_pair_accuracy(df, min_gap=0.2, seed=seed)
    assert got["n_pairs"] == len(want) > 100
    assert np.isclose(got["pair_acc"], want.mean())
    per_task = matched_pair_table(df, 0.2, seed).filter(pl.col("task") == "b")
    assert np.isclose(per_task["pair_acc"][0], brute_force(df.filter(pl.col("task") == "b"), 0.2).mean())


def test_label_shuffle_sits_at_chance_and_a_perfect_probe_at_one():
    df = pair_frame(5, n=3000, noise=0.0).with_columns(pl.col("label").alias("score"))
    got = matched_pair_accuracy(df, min_gap=0.2, seed=0)
    assert got["pair_acc"] == 1.0
    assert abs(got["shuffle_acc"] - 0.5) < 0.02  # thousands of seeded coin flips
    assert matched_pair_accuracy(df, seed=0) == got and matched_pair_accuracy(df, seed=1) != got
    # pairs need the same task and the same timestep: a constant-per-group label gives none
    flat = df.with_columns(pl.lit(1.0).alias("label"))
    assert matched_pair_accuracy(flat)["n_pairs"] == 0
    with pytest.raises(ValueError, match="missing"):
        matched_pair_accuracy(df.drop("t"))


def test_goal_swap_scores_vision_only_is_exactly_zero():
    rng = np.random.default_rng(0)
    X = rng.standard_normal((200, 6))
    probe = RidgeProbe(cv=2).fit(X, X[:, 0] + 0.1 * rng.standard_normal(200), np.arange(200) % 4)
    orig = rng.standard_normal((10, 6)).astype(np.float32)
    moved = orig + np.float32(0.5) * rng.standard_normal((10, 6)).astype(np.float32)
    base = {
        "episode_id": [f"e{i}" for i in range(10)],
        "t": list(range(10)),
        "task": ["a"] * 5 + ["b"] * 5,
        "swap_task": ["z"] * 10,
    }
    same = goal_swap_scores(pl.DataFrame({**base, "feature": list(orig), "feature_orig": list(orig)}), probe)
    s = goal_swap_summary(same).row(0, named=True)
    assert s == {"pairs": 10, "score_delta": 0.0, "pos_frac": 0.0, "feature_l2": 0.0, "cosine": 1.0}
    diff = goal_swap_scores(pl.DataFrame({**base, "feature": list(moved), "feature_orig": list(orig)}), probe)
    want = probe.predict(orig.astype(np.float64)) - probe.predict(moved.astype(np.float64))
    assert np.allclose(diff["delta"].to_numpy(), want)
    assert np.allclose(diff["feature_l2"].to_numpy(), np.linalg.norm(orig - moved, axis=1), rtol=1e-6)
    assert goal_swap_summary(diff, ["task"]).height == 2


def test_representation_table_picks_best_layers_and_orders_by_task_r2(tmp_path):
    runs = []
    values = {
        ("enc", "l1", "demo"): [0.5, 0.7],
        ("enc", "l2", "demo"): [0.8, 0.9],
        ("enc", "l1", "task"): [0.4, 0.2],
        ("enc", "l2", "task"): [0.1, 0.1],
        ("base", "features", "demo"): [0.1, 0.1],
        ("base", "features", "task"): [0.5, 0.6],
    }
    for (backbone, layer, split), r2s in values.items():
        for seed, r2 in enumerate(r2s):
            p = tmp_path / f"{backbone}_{layer}_{split}_{seed}.json"
            p.write_text(
                json.dumps(
                    {
                        "backbone": backbone,
                        "kind": backbone,
                        "layer": layer,
                        "oracle": False,
                        "target": "value_mc",
                        "split": split,
                        "seed": seed,
                        "r2": r2,
                        "alpha": 1.0,
                        "spearman": 0.0,
                        "rmse": 0.0,
                        "mae": 0.0,
                        "n_train": 1,
                        "n_test": 1,
                    }
                )
            )
            runs.append(str(p))
    table = representation_table(read_metrics(runs))
    assert table["family"].to_list() == ["base", "enc"]
    enc = table.filter(pl.col("family") == "enc").row(0, named=True)
    assert enc["demo_best_layer"] == "l2" and np.isclose(enc["demo_r2"], 0.85)
    assert (
        enc["task_best_layer"] == "l1"
        and np.isclose(enc["task_r2"], 0.3)
        and np.isclose(enc["task_r2_sd"], 0.1)
    )
    paths = write_table(table, tmp_path / "t" / "representation", "Caption with R² & 50%")
    assert [p.suffix for p in paths] == [".csv", ".md", ".tex"]
    assert pl.read_csv(paths[0]).equals(table)
    assert "0.8500" in paths[1].read_text() and r"50\%" in paths[2].read_text()


def test_matched_pairs_use_held_out_rows_only():
    """Table 2 scores pairs of the probe's test rows (``controls.rows: test``): the many training rows, ranked
    backwards here, would flip the accuracy if they leaked in."""
    from vlaprobe.reporting.tables import matched_pair_report

    rows = []
    for t in range(4):
        for i, label in enumerate((0.0, 0.5, 1.0)):
            rows.append({"task": "a", "t": t, "role": "test", "label": label, "score": float(i)})
        for i, label in enumerate((0.0, 0.25, 0.5, 0.75, 1.0)):
            rows.append({"task": "a", "t": t, "role": "train", "label": label, "score": float(-i)})
    df = pl.DataFrame(rows)
    want_test = brute_force(df.filter(pl.col("role") == "test"), 0.2)
    want_all = brute_force(df, 0.2)
    assert want_test.mean() == 1.0 and want_all.mean() < 0.5  # the case tells the two apart
    held_out, _ = matched_pair_report(df, {"seed 1": df}, min_gap=0.2)
    everything, _ = matched_pair_report(df, {"seed 1": df}, min_gap=0.2, rows="all")
    prim = held_out.filter(pl.col("probe_set") == "primary probe").row(0, named=True)
    assert prim["pair_acc"] == 1.0 and prim["pairs_or_runs"] == f"{len(want_test)} pairs"
    assert np.isclose(everything.row(0, named=True)["pair_acc"], want_all.mean())
    robust = held_out.filter(pl.col("probe_set") == "seed/layer robustness").row(0, named=True)
    assert robust["pair_acc"] == 1.0
