"""Parquet column contracts between stages (the README, "Opening the artifacts"): names and types that later stages rely on."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa

from . import arrow, parquet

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


LABEL_COLUMNS = ("episode_id", "t", "T", "success", "value_mc", "progress", "time_to_go")  # what the labels need


def check_rollout_table(table: pa.Table | str | Path, gamma: float | None = None,
                        columns: tuple[str, ...] | None = None) -> pa.Table:
    """Check columns, types and per-episode invariants of a rollout table; returns the table.

    Invariants: (episode_id, t) unique, t runs 0..T-1 within each episode, T and success are constant per
    episode, and value_mc, progress and time_to_go follow their definitions (gamma from the file metadata
    if not given). ``columns`` limits the check (and a file's read) to those columns, e.g.
    ``LABEL_COLUMNS`` for a stage that reads the labels only. Errors name the file, column and first bad row.
    """
    where = "rollout table"
    if not isinstance(table, pa.Table):
        path = Path(table)
        if not path.exists():
            raise ContractError(f"no rollout table at {path}")
        where = str(path)
        present = set(parquet.schema(path).names)  # a missing column is a contract problem, reported below
        table = parquet.read_table(path, columns=None if columns is None else [c for c in columns if c in present])
    expected = {k: v for k, v in ROLLOUT_COLUMNS.items() if columns is None or k in columns}
    problems = []
    for name, typ in expected.items():
        if name not in table.column_names:
            problems.append(f"missing column {name!r}")
        elif not table.schema.field(name).type.equals(typ):
            problems.append(f"column {name!r} has type {table.schema.field(name).type}, expected {typ}")
    if problems:
        raise ContractError(f"{where} breaks the rollout contract: " + "; ".join(problems))
    if not {"episode_id", "t", "T"} <= set(expected):
        return table
    if gamma is None:
        meta = table.schema.metadata or {}
        gamma = float(meta.get(b"vlaprobe.gamma", b"0.99"))
    ids = arrow.to_numpy(table.column("episode_id"))
    t = arrow.to_numpy(table.column("t"))
    T = arrow.to_numpy(table.column("T"))
    has = set(expected)
    success = arrow.to_numpy(table.column("success")) if "success" in has else None
    value = arrow.to_numpy(table.column("value_mc")) if "value_mc" in has and success is not None else None
    for eid in np.unique(ids):
        rows = np.flatnonzero(ids == eid)
        n = len(rows)
        order = np.sort(t[rows])
        if not np.array_equal(order, np.arange(n)) or np.any(T[rows] != n):
            dup = order[np.flatnonzero(np.diff(order) == 0)]
            gap = np.flatnonzero(order != np.arange(n))
            what = (f"t = {int(dup[0])} appears twice" if len(dup) else f"t = {int(order[gap[0]])} where "
                    f"{int(gap[0])} belongs" if len(gap) else f"T is not {n} (its frame count)")
            raise ContractError(f"{where}: episode {eid}: frames must be t = 0..T-1 once each ({what}; "
                                f"first row {int(rows[0])})")
        if success is not None and len(set(success[rows].tolist())) != 1:
            raise ContractError(f"{where}: episode {eid}: column 'success' must be constant within an episode")
        if value is not None:
            tt = t[rows].astype(np.float64)
            expect = gamma ** (n - 1 - tt) if success[rows][0] else np.zeros(n)
            bad = np.flatnonzero(~np.isclose(value[rows], expect, rtol=1e-12, atol=0))
            if len(bad):
                k = rows[bad[0]]
                raise ContractError(f"{where}: column 'value_mc', row {int(k)} (episode {eid}, t = {int(t[k])}): "
                                    f"{value[k]!r}, expected {expect[bad[0]]!r} (gamma**(T-1-t) on success, 0 on "
                                    f"failure; gamma={gamma}, success={bool(success[rows][0])})")
    for name, expect in (("progress", t / np.maximum(T, 1)), ("time_to_go", (T - t) / np.maximum(T, 1))):
        if name in has:
            bad = np.flatnonzero(~np.isclose(arrow.to_numpy(table.column(name)), expect, rtol=1e-12, atol=0))
            if len(bad):
                raise ContractError(f"{where}: column {name!r}, row {int(bad[0])}: does not follow its definition")
    return table


def check_feature_shard(feature: str | Path, rollout: str | Path) -> pa.Table:
    """A feature shard has the rollout's (episode_id, t) rows in order, finite float32 features of the
    dimension its metadata states, and backbone/layer/dim metadata; returns the feature table."""
    table = parquet.read_table(feature)
    meta = table.schema.metadata or {}
    for key in (b"vlaprobe.backbone", b"vlaprobe.layer", b"vlaprobe.dim"):
        if key not in meta:
            raise ContractError(f"{feature}: metadata lacks {key.decode()}")
    typ = table.schema.field("feature").type if "feature" in table.column_names else None
    dim = int(meta[b"vlaprobe.dim"])
    if not (isinstance(typ, pa.FixedSizeListType) and typ.list_size == dim and typ.value_type == pa.float32()):
        raise ContractError(f"{feature}: 'feature' must be fixed_size_list<float32>[{dim}], got {typ}")
    ref = parquet.read_table(rollout, columns=["episode_id", "t"])
    if not (table.column("episode_id").equals(ref.column("episode_id")) and table.column("t").equals(ref.column("t"))):
        raise ContractError(f"{feature}: rows are not the rollout shard's (episode_id, t) rows in order")
    values = arrow.to_numpy(table.column("feature").combine_chunks().flatten())
    if not np.all(np.isfinite(values)):
        raise ContractError(f"{feature}: features contain NaN or inf")
    return table
