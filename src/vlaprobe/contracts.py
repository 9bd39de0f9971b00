"""Parquet column contracts between stages (the README, "Opening the artifacts"): names and types that later stages rely on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

# The rollout frame table: one row per frame t = 0..T-1 of an episode of length T.
ROLLOUT_COLUMNS: dict[str, pa.DataType] = {
    "episode_id": pa.string(),
    "suite": pa.string(),
    "task": pa.string(),
    "instruction": pa.string(),
    "init_index": pa.int32(),
    "episode_seed": pa.int64(),
    "policy": pa.string(),
    "t": pa.int32(),
    "T": pa.int32(),
    "success": pa.bool_(),
    "value_mc": pa.float64(),
    "progress": pa.float64(),
    "time_to_go": pa.float64(),
    "action": pa.list_(pa.float32()),
    "reward": pa.float32(),
    "proprio": pa.list_(pa.float32()),
    "object_state": pa.list_(pa.float32()),
    "sim_state": pa.list_(pa.float64()),
    "image": pa.binary(),
}
# Columns beyond the contract that rollout shards also carry.
ROLLOUT_EXTRA_COLUMNS: dict[str, pa.DataType] = {
    "episode_index": pa.int32(),
    "block": pa.int32(),
    "step_s": pa.float64(),
    "render_s": pa.float64(),
}
# Columns that measure time, and so differ between otherwise identical runs.
TIMING_COLUMNS = ("step_s", "render_s")


class ContractError(ValueError):
    """A table that breaks a stage contract; the message says which columns or invariants."""


def rollout_schema(extra_cameras: tuple[str, ...] = ()) -> pa.Schema:
    cols = {**ROLLOUT_COLUMNS, **{f"image_{c}": pa.binary() for c in extra_cameras}, **ROLLOUT_EXTRA_COLUMNS}
    return pa.schema([pa.field(k, v) for k, v in cols.items()])


def check_rollout_table(table: pa.Table | str | Path, gamma: float | None = None) -> pa.Table:
    """Check columns, types and per-episode invariants of a rollout table; returns the table.

    Invariants: t runs 0..T-1 within each episode, T and success are constant per episode, and
    value_mc, progress and time_to_go follow their definitions (gamma from the file metadata if not given).
    """
    if not isinstance(table, pa.Table):
        path = Path(table)
        if not path.exists():
            raise ContractError(f"no rollout table at {path}")
        table = pq.read_table(path)
    problems = []
    for name, typ in ROLLOUT_COLUMNS.items():
        if name not in table.column_names:
            problems.append(f"missing column {name!r}")
        elif not table.schema.field(name).type.equals(typ):
            problems.append(f"column {name!r} has type {table.schema.field(name).type}, expected {typ}")
    if problems:
        raise ContractError("rollout table breaks the contract: " + "; ".join(problems))
    if gamma is None:
        meta = table.schema.metadata or {}
        gamma = float(meta.get(b"vlaprobe.gamma", b"0.99"))
    ids = table.column("episode_id").to_numpy(zero_copy_only=False)
    t = table.column("t").to_numpy()
    T = table.column("T").to_numpy()
    success = table.column("success").to_numpy(zero_copy_only=False)
    value = table.column("value_mc").to_numpy()
    for eid in np.unique(ids):
        rows = np.flatnonzero(ids == eid)
        n = len(rows)
        if not np.array_equal(np.sort(t[rows]), np.arange(n)) or np.any(T[rows] != n):
            raise ContractError(f"episode {eid}: frames must be t = 0..T-1 with T = {n}")
        if len(set(success[rows].tolist())) != 1:
            raise ContractError(f"episode {eid}: success must be constant within an episode")
        tt = t[rows].astype(np.float64)
        expect = gamma ** (n - 1 - tt) if success[rows][0] else np.zeros(n)
        if not np.allclose(value[rows], expect, rtol=1e-12, atol=0):
            raise ContractError(f"episode {eid}: value_mc is not gamma**(T-1-t) (gamma={gamma}) / 0")
    for name, expect in (("progress", t / np.maximum(T, 1)), ("time_to_go", (T - t) / np.maximum(T, 1))):
        if not np.allclose(table.column(name).to_numpy(), expect, rtol=1e-12, atol=0):
            raise ContractError(f"column {name!r} does not follow its definition")
    return table


def check_feature_shard(feature: str | Path, rollout: str | Path) -> pa.Table:
    """A feature shard has the rollout's (episode_id, t) rows in order, finite float32 features of the
    dimension its metadata states, and backbone/layer/dim metadata; returns the feature table."""
    table = pq.read_table(feature)
    meta = table.schema.metadata or {}
    for key in (b"vlaprobe.backbone", b"vlaprobe.layer", b"vlaprobe.dim"):
        if key not in meta:
            raise ContractError(f"{feature}: metadata lacks {key.decode()}")
    typ = table.schema.field("feature").type if "feature" in table.column_names else None
    dim = int(meta[b"vlaprobe.dim"])
    if not (isinstance(typ, pa.FixedSizeListType) and typ.list_size == dim and typ.value_type == pa.float32()):
        raise ContractError(f"{feature}: 'feature' must be fixed_size_list<float32>[{dim}], got {typ}")
    ref = pq.read_table(rollout, columns=["episode_id", "t"])
    if not (table.column("episode_id").equals(ref.column("episode_id")) and table.column("t").equals(ref.column("t"))):
        raise ContractError(f"{feature}: rows are not the rollout shard's (episode_id, t) rows in order")
    values = table.column("feature").combine_chunks().flatten().to_numpy()
    if not np.all(np.isfinite(values)):
        raise ContractError(f"{feature}: features contain NaN or inf")
    return table
