"""One probe job: a backbone layer's feature shards and their rollout shards -> a fitted probe, held-out
metrics and per-row scores (the probe-output contract: docs, artifacts)."""

from __future__ import annotations

import json
import logging
import math
import time
from typing import Any

import numpy as np
import polars as pl
import pyarrow as pa

from .. import __version__
from ..storage import arrow, parquet
from ..storage.atomic import atomic_outputs
from ..storage.contracts import check_rollout_table, check_unique_episodes, feature_identity, rollout_identity
from ..storage.identity import check_identity, config_sha, hash_of_identities, identity_metadata, identity_of
from ..storage.layout import parse_result
from ..targets import target_values
from .metrics import probe_metrics
from .ridge import ProbeInputError, RidgeProbe
from .splits import held_out_mask, split_groups

log = logging.getLogger(__name__)

FRAME_COLUMNS = [
    "episode_id",
    "t",
    "suite",
    "task",
    "init_index",
    "T",
    "success",
    "value_mc",
    "progress",
    "time_to_go",
]


def load_probe_data(
    features: list[str], rollouts: list[str], gamma: float | None = None, expect: dict[str, Any] | None = None
) -> tuple[np.ndarray, pl.DataFrame]:
    """Stack feature shards into one float32 matrix beside their frames' labels and groups.

    ``features[i]`` must be the feature shard of ``rollouts[i]``: same (episode_id, t) rows in order, computed
    from that very rollout shard, of the backbone and layer ``expect`` names; the rollout shards' value_mc is
    at ``gamma`` (the config's) and their episode ids are unique across them. The matrix is allocated once
    from the shards' metadata, so peak memory is about one copy of it.
    """
    if len(features) != len(rollouts) or not features:
        raise ProbeInputError(
            f"need one feature shard per rollout shard, got {len(features)} and {len(rollouts)}"
        )
    for f in features:
        feature_identity(f, None, {"stage": "features", **(expect or {})})
    dims = {int(parquet.schema(f).metadata[b"vlaprobe.dim"]) for f in features}
    if len(dims) != 1:
        raise ProbeInputError(f"feature shards disagree on their dimension: {sorted(dims)}")
    d = dims.pop()
    rows = [parquet.open_file(f).metadata.num_rows for f in features]
    X = np.empty((sum(rows), d), dtype=np.float32)
    frames, identities, at = [], {}, 0
    for feat, roll, n in zip(features, rollouts, rows):
        table = check_rollout_table(roll, gamma=gamma, columns=tuple(FRAME_COLUMNS))  # labels checked
        identities[roll] = rollout_identity(table, roll)
        feature_identity(feat, None, None, identities[roll])
        meta = pl.from_arrow(table.select(FRAME_COLUMNS))
        table = parquet.read_table(feat, columns=["episode_id", "t", "feature"])
        if (
            table.num_rows != meta.height
            or table.column("episode_id").to_pylist() != meta["episode_id"].to_list()
            or table.column("t").to_pylist() != meta["t"].to_list()
        ):
            raise ProbeInputError(f"{feat}: rows do not match its rollout shard {roll} (episode_id, t)")
        flat = arrow.to_numpy(table.column("feature").combine_chunks().flatten())
        if not np.all(np.isfinite(flat)):
            raise ProbeInputError(f"{feat}: features contain NaN or inf")
        X[at : at + n] = flat.reshape(n, d)
        frames.append(meta)
        at += n
    check_unique_episodes(identities)
    return X, pl.concat(frames)


def run_probe(
    features: list[str],
    rollouts: list[str],
    outputs: dict[str, str],
    *,
    target: str = "value_mc",
    split: str = "demo",
    seed: int = 0,
    test_fraction: float = 0.2,
    alphas=None,
    cv: int = 5,
    threads: int = 1,
    info: dict[str, Any] | None = None,
    gamma: float | None = None,
) -> dict[str, Any]:
    """Fit one seeded probe and write ``outputs`` = {"probe": .npz, "metrics": .json, "predictions": .parquet}.

    Training rows are those outside the seeded held-out groups; the CV folds group them the same way.
    ``info`` (backbone, kind, layer, oracle, ...) is recorded in the metrics as is; the shards must be of its
    backbone and layer, and their value_mc at ``gamma`` (rollouts.gamma; None: the shards' own). The probe and
    its metrics carry its identity (``probe_identity``).
    """
    from threadpoolctl import threadpool_limits

    t0 = time.perf_counter()
    info = dict(info or {})
    asked = {k: info[k] for k in ("backbone", "layer") if k in info}
    X, frames = load_probe_data(features, rollouts, gamma, asked)
    y = target_values(frames, target)
    test = held_out_mask(frames, split, test_fraction, seed)
    groups = split_groups(frames, split)
    settings = {
        "target": target,
        "split": split,
        "seed": seed,
        "test_fraction": test_fraction,
        "cv": cv,
        "alphas": None if alphas is None else list(alphas),
        "info": info,
    }
    identity = probe_identity(features, rollouts, settings, X.shape[1], gamma)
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
        "vlaprobe_version": __version__,
        **info,
        "target": target,
        "split": split,
        "seed": seed,
        "gamma": identity["gamma"],
        "config_sha": identity["config_sha"],
        "identity": identity,
        "test_fraction": test_fraction,
        "cv": cv,
        "alpha": probe.alpha_,
        "alphas": probe.alphas.tolist(),
        "cv_r2": probe.cv_scores_.tolist(),
        "n_train": int((~test).sum()),
        "n_test": int(test.sum()),
        "n_features": int(X.shape[1]),
        "test_groups": sorted(set(groups[test].tolist())),
        **held,
        "train_r2": train["r2"],
        "fit_s": fit_s,
        "features": list(features),
    }
    pred = pa.table(
        {
            "episode_id": frames["episode_id"].to_arrow(),
            "t": frames["t"].to_arrow(),
            "task": frames["task"].to_arrow(),
            "role": arrow.array(np.where(test, "test", "train")),
            "label": arrow.array(y),
            "score": arrow.array(score),
        }
    )
    _write_atomically(outputs, probe, metrics, pred, identity)
    log.info(
        "%s: alpha %.3g, held-out R2 %.4f, Spearman %.4f (%.1f s)",
        where,
        probe.alpha_,
        held["r2"],
        held["spearman"],
        fit_s,
    )
    return metrics


def _json_safe(obj):
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_json_safe(v) for v in obj]
    return obj


def probe_identity(
    features: list[str], rollouts: list[str], settings: dict[str, Any], dim: int, gamma: float | None
) -> dict[str, Any]:
    """What a probe is: backbone, layer, target, split, seed, input width, the discount of its target, a hash
    of the identity records of the shards it was fitted on and of its settings."""
    info = settings["info"]
    if (
        gamma is None and rollouts
    ):  # the shards' own, as recorded (check_rollout_table held their value_mc to it)
        gamma = (identity_of(parquet.schema(rollouts[0]).metadata) or {}).get("gamma")
    shards = [feature_identity(f, None) for f in features]
    return {
        "artifact": "probe",
        **{k: info[k] for k in ("backbone", "layer") if k in info},
        "target": settings["target"],
        "split": settings["split"],
        "seed": int(settings["seed"]),
        "dim": int(dim),
        "gamma": gamma,
        "shards_sha": hash_of_identities(shards),
        "config_sha": config_sha(settings),
    }


def _write_atomically(
    outputs: dict[str, str], probe: RidgeProbe, metrics: dict, pred: pa.Table, identity: dict[str, Any]
) -> None:
    missing = {"probe", "metrics", "predictions"} - set(outputs)
    if missing:
        raise ValueError(f"outputs lack {sorted(missing)}")
    with atomic_outputs(outputs) as tmp:
        save_probe(probe, tmp["probe"], identity)
        tmp["metrics"].write_text(json.dumps(_json_safe(metrics), indent=1))
        parquet.write_table(pred.replace_schema_metadata(identity_metadata(identity)), tmp["predictions"])


def save_probe(probe: RidgeProbe, path, identity: dict[str, Any] | None = None) -> None:
    """A fitted probe as ``.npz`` (what ``load_probe`` reads), with its identity record (``probe_identity``)."""
    extra = {"identity": np.array(json.dumps(identity, sort_keys=True))} if identity is not None else {}
    with open(path, "wb") as fh:
        np.savez(fh, **probe.state(), **extra)


def load_probe(path: str, expect: dict[str, Any] | None = None) -> RidgeProbe:
    """A fitted probe back from its ``.npz`` (its identity record as ``.identity``, None for a probe written
    before probes had one), refused unless it is the probe its path names in the DAG's layout and ``expect``
    asks for (backbone, layer, ...), or where the file is no probe."""
    from pathlib import Path

    if not Path(path).is_file():
        raise FileNotFoundError(f"no probe file at {path}")
    try:
        with np.load(path, allow_pickle=False) as state:
            arrays = dict(state)
        probe = RidgeProbe.from_state(arrays)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise ProbeInputError(
            f"{path}: not a probe file (the probe.npz a probe job writes): "
            f"{str(exc).splitlines()[0][:160] if str(exc) else type(exc).__name__}"
        ) from None
    probe.identity = json.loads(str(arrays["identity"])) if "identity" in arrays else None
    claimed = parse_result("probe_output", path) or {}
    check_identity(
        path,
        probe.identity,
        {k: v for k, v in claimed.items() if k not in ("kind", "ext")},
        "is what its path names (a probe of another run copied here?)",
    )
    check_identity(path, probe.identity, expect or {})
    return probe
