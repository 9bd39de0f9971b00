"""One probe job: a backbone layer's feature shards and their rollout shards -> a fitted probe, held-out
metrics and per-row scores (the probe-output contract in the README, "Opening the artifacts")."""

from __future__ import annotations

import json
import logging
import math
import time
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa

from .. import __version__, arrow, parquet
from ..atomic import atomic_outputs
from ..contracts import check_rollout_table
from ..targets import target_values
from .metrics import probe_metrics
from .ridge import ProbeInputError, RidgeProbe
from .splits import split_groups, held_out_mask

log = logging.getLogger(__name__)

FRAME_COLUMNS = ["episode_id", "t", "suite", "task", "init_index", "T", "success", "value_mc", "progress",
                 "time_to_go"]


def load_probe_data(features: list[str], rollouts: list[str]) -> tuple[np.ndarray, pl.DataFrame]:
    """Stack feature shards into one float32 matrix beside their frames' labels and groups.

    ``features[i]`` must be the feature shard of ``rollouts[i]``: same (episode_id, t) rows in order.
    The matrix is allocated once from the shards' metadata, so peak memory is about one copy of it.
    """
    if len(features) != len(rollouts) or not features:
        raise ProbeInputError(f"need one feature shard per rollout shard, got {len(features)} and {len(rollouts)}")
    dims = {int(parquet.schema(f).metadata[b"vlaprobe.dim"]) for f in features}
    if len(dims) != 1:
        raise ProbeInputError(f"feature shards disagree on their dimension: {sorted(dims)}")
    d = dims.pop()
    rows = [parquet.open_file(f).metadata.num_rows for f in features]
    X = np.empty((sum(rows), d), dtype=np.float32)
    frames, at = [], 0
    for feat, roll, n in zip(features, rollouts, rows):
        meta = pl.from_arrow(check_rollout_table(roll, columns=tuple(FRAME_COLUMNS)))  # labels checked
        table = parquet.read_table(feat, columns=["episode_id", "t", "feature"])
        if (table.num_rows != meta.height
                or table.column("episode_id").to_pylist() != meta["episode_id"].to_list()
                or table.column("t").to_pylist() != meta["t"].to_list()):
            raise ProbeInputError(f"{feat}: rows do not match its rollout shard {roll} (episode_id, t)")
        flat = arrow.to_numpy(table.column("feature").combine_chunks().flatten())
        if not np.all(np.isfinite(flat)):
            raise ProbeInputError(f"{feat}: features contain NaN or inf")
        X[at:at + n] = flat.reshape(n, d)
        frames.append(meta)
        at += n
    return X, pl.concat(frames)


def run_probe(features: list[str], rollouts: list[str], outputs: dict[str, str], *, target: str = "value_mc",
              split: str = "demo", seed: int = 0, test_fraction: float = 0.2, alphas=None, cv: int = 5,
              threads: int = 1, info: dict[str, Any] | None = None) -> dict[str, Any]:
    """Fit one seeded probe and write ``outputs`` = {"probe": .npz, "metrics": .json, "predictions": .parquet}.

    Training rows are those outside the seeded held-out groups; the CV folds group them the same way.
    ``info`` (backbone, kind, layer, oracle, ...) is recorded in the metrics as is.
    """
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    X, frames = load_probe_data(features, rollouts)
    y = target_values(frames, target)
    test = held_out_mask(frames, split, test_fraction, seed)
    groups = split_groups(frames, split)
    info = dict(info or {})
    name = "/".join(str(info[k]) for k in ("backbone", "layer") if k in info) or "?"
    where = f"probe {name} ({target}, {split} split, seed {seed})"
    log.info("%s: %d rows x %d features, %d held out", where, X.shape[0], X.shape[1], int(test.sum()))
    kwargs = {"cv": cv} if alphas is None else {"cv": cv, "alphas": alphas}
    with threadpool_limits(limits=max(1, int(threads))):
        try:
            probe = RidgeProbe(**kwargs).fit(X[~test], y[~test], groups[~test])
        except ProbeInputError as exc:
            raise ProbeInputError(f"{where}: {exc}") from exc
        score = probe.predict(X)
    fit_s = time.perf_counter() - t0
    tasks = frames["task"].to_numpy()
    held = probe_metrics(y[test], score[test], tasks[test])
    train = probe_metrics(y[~test], score[~test], tasks[~test])
    metrics = {
        "vlaprobe_version": __version__, **info, "target": target, "split": split, "seed": seed,
        "test_fraction": test_fraction, "cv": cv, "alpha": probe.alpha_, "alphas": probe.alphas.tolist(),
        "cv_r2": probe.cv_scores_.tolist(), "n_train": int((~test).sum()), "n_test": int(test.sum()),
        "n_features": int(X.shape[1]), "test_groups": sorted(set(groups[test].tolist())),
        **held, "train_r2": train["r2"], "fit_s": fit_s, "features": list(features),
    }
    pred = pa.table({
        "episode_id": frames["episode_id"].to_arrow(), "t": frames["t"].to_arrow(),
        "task": frames["task"].to_arrow(),
        "role": arrow.array(np.where(test, "test", "train")), "label": arrow.array(y),
        "score": arrow.array(score),
    })
    _write_atomically(outputs, probe, metrics, pred)
    log.info("%s: alpha %.3g, held-out R2 %.4f, Spearman %.4f (%.1f s)", where, probe.alpha_, held["r2"],
             held["spearman"], fit_s)
    return metrics


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    return obj


def _write_atomically(outputs: dict[str, str], probe: RidgeProbe, metrics: dict, pred: pa.Table) -> None:
    missing = {"probe", "metrics", "predictions"} - set(outputs)
    if missing:
        raise ValueError(f"outputs lack {sorted(missing)}")
    with atomic_outputs(outputs) as tmp:
        with open(tmp["probe"], "wb") as fh:
            np.savez(fh, **probe.state())
        tmp["metrics"].write_text(json.dumps(_json_safe(metrics), indent=1))
        parquet.write_table(pred, tmp["predictions"])


def load_probe(path: str) -> RidgeProbe:
    """A fitted probe back from its ``.npz``."""
    with np.load(path) as state:
        return RidgeProbe.from_state(dict(state))
