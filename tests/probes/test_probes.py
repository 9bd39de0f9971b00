"""Ridge probes against scikit-learn, seeded splits, metrics, bad input, and the probe job's outputs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy.stats import rankdata, spearmanr
from sklearn.linear_model import Ridge
from sklearn.metrics import r2_score
from sklearn.model_selection import GridSearchCV, GroupKFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

from vlaprobe.features import feature_table
from vlaprobe.probes import (
    DEFAULT_ALPHAS,
    ProbeInputError,
    RidgeProbe,
    group_folds,
    held_out_mask,
    load_probe,
    load_probe_data,
    probe_metrics,
    run_probe,
    split_groups,
)
from vlaprobe.probes.metrics import average_ranks
from vlaprobe.storage.contracts import ROLLOUT_COLUMNS, ContractError

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def synthetic(seed, n=1500, d=40, n_groups=23, dtype=np.float64):
    rng = np.random.default_rng(seed)
    X = (rng.standard_normal((n, d)) * rng.uniform(0.1, 20, d) + rng.uniform(-50, 50, d)).astype(dtype)
    X[:, 1] = 3.0  # a constant column: standardized to zero, as StandardScaler does
    groups = rng.integers(0, n_groups, n)
    y = (
        X[:, 2:8].astype(np.float64) @ rng.standard_normal(6) * 0.05
        + rng.standard_normal(n)
        + 0.3 * (groups % 4)
    )
    return X, y, groups


@pytest.mark.parametrize("seed,alpha", [(0, 0.01), (1, 3.16), (2, 1000.0)])
def test_fixed_alpha_predictions_match_sklearn_ridge_on_standardized_data(seed, alpha):
    X, y, groups = synthetic(seed)
    probe = RidgeProbe(alphas=[alpha], cv=3).fit(X, y, groups)
    scaler = StandardScaler().fit(X)
    ref = Ridge(alpha=alpha).fit(scaler.transform(X), y)
    X_new = synthetic(seed + 10)[0]
    want = ref.predict(scaler.transform(X_new))
    assert np.allclose(probe.predict(X_new), want, rtol=1e-6, atol=1e-6 * np.abs(want).max())
    assert np.allclose(probe.coef_, ref.coef_, rtol=1e-6, atol=1e-9)
    assert np.allclose(probe.mean_, scaler.mean_) and np.allclose(probe.scale_, scaler.scale_)


@pytest.mark.parametrize("seed,cv", [(3, 5), (4, 3), (5, 4)])
def test_grouped_cv_matches_gridsearchcv_with_groupkfold(seed, cv):
    X, y, groups = synthetic(seed, n=1200 + 100 * seed, d=30 + seed)
    alphas = list(DEFAULT_ALPHAS)
    probe = RidgeProbe(alphas=alphas, cv=cv).fit(X, y, groups)
    search = GridSearchCV(
        make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": alphas}, cv=GroupKFold(cv)
    ).fit(X, y, groups=groups)
    assert probe.alpha_ == search.best_params_["ridge__alpha"]
    assert np.allclose(probe.cv_scores_, search.cv_results_["mean_test_score"], rtol=1e-9, atol=1e-10)
    assert np.allclose(probe.predict(X), search.predict(X), rtol=1e-6, atol=1e-9)


def test_ridge_path_solves_a_numerically_indefinite_system_without_eigenvalues(monkeypatch):
    # A float32 Gram of collinear features (the bilinear fusion's head) is PSD only up to rounding: at small
    # alphas A + aI has negative eigenvalues, the SPD tridiagonal solve refuses it and an LU solve stands in.
    from vlaprobe.probes.ridge import ridge_path

    rng = np.random.default_rng(0)
    V = np.linalg.qr(rng.standard_normal((60, 60)))[0]
    lam = np.r_[rng.uniform(1, 100, 50), -rng.uniform(0.02, 0.05, 10)]  # indefinite at alpha < 0.05
    A = (V * lam) @ V.T
    A = (A + A.T) / 2
    b = rng.standard_normal(60)
    alphas = np.array([0.01, 0.1, 1.0, 100.0])

    def no_eigh(*args, **kwargs):
        raise AssertionError("the eigenvalue fallback ran")

    monkeypatch.setattr(np.linalg, "eigh", no_eigh)
    Y = ridge_path(A, b, alphas)
    want = np.stack([np.linalg.solve(A + a * np.eye(60), b) for a in alphas], axis=1)
    assert np.allclose(Y, want, rtol=1e-8, atol=1e-10 * np.abs(want).max())


def test_float32_features_accumulate_in_float64():
    X, y, groups = synthetic(6, n=4000, d=20, dtype=np.float32)
    a = RidgeProbe(cv=4, chunk_rows=512).fit(X, y, groups)
    b = RidgeProbe(cv=4).fit(X.astype(np.float64), y, groups)
    assert a.alpha_ == b.alpha_
    assert np.allclose(a.predict(X), b.predict(X), rtol=1e-5, atol=1e-5)


def test_group_folds_are_groupkfolds():
    rng = np.random.default_rng(7)
    groups = rng.choice([f"g{i}" for i in range(17)], size=900, p=np.arange(1, 18) / np.arange(1, 18).sum())
    folds = group_folds(groups, 5)
    for f, (_, test) in enumerate(GroupKFold(5).split(np.zeros(len(groups)), groups=groups)):
        assert np.array_equal(np.flatnonzero(folds == f), test)


def test_bad_input_fails_clearly():
    X, y, groups = synthetic(8, n=200)
    with pytest.raises(ProbeInputError, match=r"fewer groups \(3\) than cross-validation folds \(cv=5\)"):
        RidgeProbe(cv=5).fit(X, y, groups % 3)
    with pytest.raises(ProbeInputError, match="constant"):
        RidgeProbe(cv=2).fit(X, np.zeros(len(y)), groups)
    bad = X.copy()
    bad[17, 3] = np.nan
    with pytest.raises(ProbeInputError, match="row 17"):
        RidgeProbe(cv=2).fit(bad, y, groups)
    with pytest.raises(ProbeInputError, match="positive"):
        RidgeProbe(alphas=[0.0, 1.0])
    with pytest.raises(ProbeInputError, match="expected"):
        RidgeProbe(cv=2).fit(X, y, groups).predict(X[:, :5])


def frames_table(n_tasks=4, inits=5, T=30, seed=0) -> pl.DataFrame:
    rows = []
    for k in range(n_tasks):
        for i in range(inits):
            ok = (i + k) % 2 == 0
            for t in range(T):
                rows.append(
                    {
                        "episode_id": f"s/task{k}/{i:06d}",
                        "t": t,
                        "suite": "s",
                        "task": f"task{k}",
                        "init_index": i,
                        "T": T,
                        "success": ok,
                        "value_mc": 0.99 ** (T - 1 - t) if ok else 0.0,
                        "progress": t / T,
                        "time_to_go": (T - t) / T,
                    }
                )
    return pl.DataFrame(rows)


def test_demo_split_holds_out_initial_states_within_every_task():
    frames = frames_table()
    mask = held_out_mask(frames, "demo", 0.4, seed=3)
    held = frames.filter(pl.Series(mask))
    assert held["task"].n_unique() == 4  # every task in the test part...
    assert frames.filter(pl.Series(~mask))["task"].n_unique() == 4  # ...and in training
    per_task = held.group_by("task").agg(pl.col("init_index").n_unique())["init_index"].to_list()
    assert per_task == [2, 2, 2, 2]
    groups = split_groups(frames, "demo")
    assert not set(groups[mask]) & set(groups[~mask])  # whole demos on one side
    assert np.array_equal(mask, held_out_mask(frames, "demo", 0.4, seed=3))
    assert not np.array_equal(mask, held_out_mask(frames, "demo", 0.4, seed=4))


def test_task_split_holds_out_whole_tasks():
    frames = frames_table(n_tasks=5)
    mask = held_out_mask(frames, "task", 0.2, seed=0)
    held = set(frames.filter(pl.Series(mask))["task"])
    assert len(held) == 1 and not held & set(frames.filter(pl.Series(~mask))["task"])
    with pytest.raises(ValueError, match="at least 2"):
        held_out_mask(frames.filter(pl.col("task") == "task0"), "task", 0.2, seed=0)
    with pytest.raises(ValueError, match="unknown split"):
        held_out_mask(frames, "episode", 0.2, seed=0)


def test_metrics_match_sklearn_and_scipy():
    rng = np.random.default_rng(1)
    y, pred = rng.random(300), rng.random(300)
    tasks = rng.choice(["a", "b", "c"], 300)
    pred = y + 0.3 * pred
    m = probe_metrics(y, pred, tasks)
    assert np.isclose(m["r2"], r2_score(y, pred)) and np.isclose(m["spearman"], spearmanr(y, pred).statistic)
    assert np.isclose(m["rmse"], np.sqrt(np.mean((y - pred) ** 2)))
    assert np.isclose(m["per_task_r2"]["b"], r2_score(y[tasks == "b"], pred[tasks == "b"]))
    # ties, as value targets have them (every frame of a failed episode is 0): average ranks, as scipy's
    ty, tp = np.round(y * 4) / 4, np.round(pred * 10) / 10
    assert np.array_equal(average_ranks(ty), rankdata(ty)) and np.array_equal(average_ranks(tp), rankdata(tp))
    assert np.isclose(probe_metrics(ty, tp, tasks)["spearman"], spearmanr(ty, tp).statistic, rtol=1e-12)


def write_shards(tmp_path, frames: pl.DataFrame, X: np.ndarray, tag="f"):
    feats, rolls = [], []
    for k, task in enumerate(sorted(set(frames["task"]))):
        idx = np.flatnonzero(frames["task"].to_numpy() == task)
        part = frames[idx.tolist()]
        roll, feat = tmp_path / f"roll{k}.parquet", tmp_path / f"{tag}{k}.parquet"
        arrow = part.to_arrow()  # in the rollout contract's types: the probe stage checks them
        pq.write_table(
            arrow.cast(pa.schema([pa.field(c, ROLLOUT_COLUMNS[c]) for c in arrow.column_names])), roll
        )
        table = feature_table(part["episode_id"].to_arrow(), part["t"].to_arrow(), X[idx])
        pq.write_table(table.replace_schema_metadata({"vlaprobe.dim": str(X.shape[1])}), feat)
        feats.append(str(feat))
        rolls.append(str(roll))
    return feats, rolls


def test_probe_job_writes_the_contract_and_its_probe_reproduces_the_scores(tmp_path):
    frames = frames_table()
    rng = np.random.default_rng(0)
    y = frames["value_mc"].to_numpy()
    X = np.c_[y + 0.1 * rng.standard_normal(len(y)), rng.standard_normal((len(y), 7))].astype(np.float32)
    feats, rolls = write_shards(tmp_path, frames, X)
    outs = {
        k: str(tmp_path / "out" / f"{k}.{e}")
        for k, e in (("probe", "npz"), ("metrics", "json"), ("predictions", "parquet"))
    }
    m = run_probe(
        feats,
        rolls,
        outs,
        target="value_mc",
        split="demo",
        seed=1,
        cv=3,
        test_fraction=0.4,
        info={"backbone": "synthetic", "layer": "features"},
    )
    saved = json.loads(open(outs["metrics"]).read())
    assert saved["backbone"] == "synthetic" and saved["alpha"] == m["alpha"] and saved["r2"] > 0.5
    pred = pl.read_parquet(outs["predictions"])
    assert pred.columns == ["episode_id", "t", "task", "role", "label", "score"]
    X_back, _ = load_probe_data(feats, rolls)
    assert np.allclose(load_probe(outs["probe"]).predict(X_back), pred["score"].to_numpy())
    test = pred.filter(pl.col("role") == "test")
    assert np.isclose(saved["r2"], r2_score(test["label"], test["score"]))
    assert saved["n_test"] == test.height and saved["n_train"] == pred.height - test.height
    # the same job in a fresh process: the same predictions, byte for byte, and no pandas imported (pyarrow's
    # converters would import it: 0.3-0.4 s of a one-second probe job)
    again = {k: v.replace("/out/", "/sub/") for k, v in outs.items()}
    code = (
        "import sys, json; from vlaprobe.probes import run_probe; feats, rolls, outs = json.loads(sys.argv[1]); "
        "run_probe(feats, rolls, outs, target='value_mc', split='demo', seed=1, cv=3, test_fraction=0.4, "
        "info={'backbone': 'synthetic', 'layer': 'features'}); "
        "assert 'pandas' not in sys.modules, 'pandas was imported'"
    )
    subprocess.run(
        [sys.executable, "-c", code, json.dumps([feats, rolls, again])],
        check=True,
        env={**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"},
    )
    assert open(again["predictions"], "rb").read() == open(outs["predictions"], "rb").read()


def test_probe_job_refuses_misaligned_shards_and_nan(tmp_path):
    frames = frames_table(n_tasks=2)
    X = np.random.default_rng(0).standard_normal((frames.height, 4)).astype(np.float32)
    feats, rolls = write_shards(tmp_path, frames, X)
    shifted = pq.read_table(feats[1])
    pq.write_table(shifted.slice(1).replace_schema_metadata(shifted.schema.metadata), feats[1])
    with pytest.raises(ProbeInputError, match=f"{feats[1]}: rows do not match"):
        load_probe_data(feats, rolls)
    X[5, 0] = np.inf
    feats, rolls = write_shards(tmp_path, frames, X, tag="nan")
    with pytest.raises(ProbeInputError, match=f"{feats[0]}: features contain NaN"):
        load_probe_data(feats, rolls)
    outs = {k: str(tmp_path / f"o.{k}") for k in ("probe", "metrics", "predictions")}
    # a shard whose labels break the contract (value 1 on a failed episode) is refused naming file, column, row
    bad = frames.with_columns(
        pl.when((pl.col("success").not_()) & (pl.col("t") == 3))
        .then(1.0)
        .otherwise(pl.col("value_mc"))
        .alias("value_mc")
    )
    feats, rolls = write_shards(tmp_path, bad, np.nan_to_num(X, posinf=0.0), tag="b")
    with pytest.raises(
        ContractError, match=r"roll0.parquet: column 'value_mc', row \d+ \(episode s/task0/000001, t = 3\)"
    ):
        load_probe_data(feats, rolls)
    constant = frames.with_columns(pl.lit(False).alias("success"), pl.lit(0.0).alias("value_mc"))
    feats, rolls = write_shards(tmp_path, constant, np.nan_to_num(X, posinf=0.0), tag="c")
    with pytest.raises(
        ProbeInputError, match=r"probe x/y \(value_mc, demo split, seed 0\): the target is constant"
    ):
        run_probe(feats, rolls, outs, cv=2, info={"backbone": "x", "layer": "y"})
    assert not any(tmp_path.glob("o.*"))  # nothing half-written


def test_feature_table_round_trip():
    x = np.arange(6, dtype=np.float32).reshape(3, 2)
    t = feature_table(pa.array(["a", "b", "c"]), pa.array([0, 1, 2]), x)
    assert np.array_equal(np.stack(t.column("feature").to_numpy(zero_copy_only=False)), x)


def test_fold_constant_columns_and_a_constant_validation_target_score_like_sklearn():
    # Dead channels (constant on one fold, varying on the other) and a fold whose target is constant:
    # both happen on small real runs; float32 rounding must not turn the first into huge standardized values.
    rng = np.random.default_rng(11)
    n, d = 600, 30
    groups = np.arange(n) % 6
    folds = group_folds(groups, 2)
    X = (0.5 + rng.standard_normal((n, d))).astype(np.float32)
    X[folds == 0, :5] = np.float32(0.25)  # constant on fold 0 only
    y = X[:, 5:10].astype(np.float64) @ rng.standard_normal(5) + rng.standard_normal(n)
    y[folds == 1] = 0.0  # fold 1's target is constant
    alphas = list(DEFAULT_ALPHAS)
    ref = GridSearchCV(
        make_pipeline(StandardScaler(), Ridge()), {"ridge__alpha": alphas}, cv=GroupKFold(2)
    ).fit(X.astype(np.float64), y, groups=groups)
    for dtype in (np.float64, np.float32):
        probe = RidgeProbe(alphas=alphas, cv=2).fit(X.astype(dtype), y, groups)
        assert np.allclose(probe.cv_scores_, ref.cv_results_["mean_test_score"], rtol=1e-5, atol=1e-6)
        assert probe.alpha_ == ref.best_params_["ridge__alpha"]


def test_table1_flags_an_r2_blown_up_by_a_near_constant_training_column():
    """A column nearly constant in the training rows that moves in the held-out rows: the standardized probe
    (equal to StandardScaler + Ridge) extrapolates wildly, and Table 1 flags the R² instead of printing a
    bare number; an ordinary feature is not flagged."""
    from vlaprobe.probes import RidgeProbe
    from vlaprobe.reporting.tables import representation_table, unstable_r2

    rng = np.random.default_rng(0)
    n = 400
    y = rng.random(n)
    groups = np.repeat(np.arange(40), 10)
    good = np.c_[y + 0.1 * rng.normal(size=n), rng.normal(size=n)]
    bad = good.copy()
    train, test = np.arange(n) < 300, np.arange(n) >= 300
    bad[train, 1] = 1e-6 * rng.normal(size=train.sum()) + 0.05 * (y[train] - 0.5) * 1e-5  # tiny, correlated
    bad[test, 1] = rng.normal(size=test.sum())  # moves in the held-out rows
    rows = []
    for name, X in (("good", good), ("bad", bad)):
        p = RidgeProbe(alphas=[1e-2, 1.0], cv=3).fit(X[train], y[train], groups[train])
        pred = p.predict(X[test])
        r2 = 1 - ((y[test] - pred) ** 2).sum() / ((y[test] - y[test].mean()) ** 2).sum()
        rows += [
            {
                "backbone": name,
                "kind": "k",
                "layer": "l",
                "oracle": False,
                "target": "value_mc",
                "split": split,
                "seed": seed,
                "r2": r2 + 0.01 * seed,
            }
            for split in ("demo", "task")
            for seed in (0, 1)
        ]
    table = representation_table(pl.DataFrame(rows))
    by = {r["family"]: r for r in table.iter_rows(named=True)}
    assert by["bad"]["task_r2"] < -1 and by["bad"]["flags"] == "demo unstable, task unstable"
    assert by["good"]["task_r2"] > 0.5 and by["good"]["flags"] is None
    assert by["bad"]["task_r2_worst_seed"] == pytest.approx(
        min(r["r2"] for r in rows if r["backbone"] == "bad")
    )
    assert unstable_r2(0.3, -1.5) and not unstable_r2(-0.5, -0.9) and unstable_r2(float("nan"))
