"""Parquet column contracts between stages (docs: artifacts): names and types that later stages rely on."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from . import arrow, parquet
from .identity import IdentityError, check_identity, config_sha, identity_of
from .layout import parse_result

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


LABEL_COLUMNS = (
    "episode_id",
    "t",
    "T",
    "success",
    "value_mc",
    "progress",
    "time_to_go",
)  # what the labels need
# Numeric columns whose every value must be finite (a NaN there fails a later stage without naming its row).
FINITE_COLUMNS = ("action", "reward", "proprio", "object_state", "sim_state")
# Of those, columns a dataset may leave unrecorded as NaN (a LeRobot dataset without ``next.reward``, which
# no stage reads: the value target comes from success); an infinity there is refused all the same.
UNRECORDED_AS_NAN = ("reward",)


def _same_kind(got: pa.DataType, want: pa.DataType) -> bool:
    """Whether ``got`` holds ``want``'s values in a layout Arrow converts losslessly: string, large_string
    and string_view; binary and its large and view forms; list, large_list and list_view of such values.
    (A table read and written back by polars comes with the large and view forms.)"""
    if got.equals(want):
        return True
    t = pa.types
    if t.is_string(want):
        return t.is_string(got) or t.is_large_string(got) or t.is_string_view(got)
    if t.is_binary(want):
        return t.is_binary(got) or t.is_large_binary(got) or t.is_binary_view(got)
    if t.is_list(want):
        lists = t.is_list(got) or t.is_large_list(got) or t.is_list_view(got) or t.is_large_list_view(got)
        return lists and _same_kind(got.value_type, want.value_type)
    return False


def canonical_types(table: pa.Table | pa.RecordBatch, contract: dict[str, pa.DataType] | None = None):
    """``table`` with every contract column of an equivalent type (``_same_kind``) cast to the contract's own
    type, so that every reader sees one layout; the table itself where nothing differs."""
    contract = contract or ROLLOUT_COLUMNS
    fields = [
        (i, f.name, contract[f.name])
        for i, f in enumerate(table.schema)
        if f.name in contract and not f.type.equals(contract[f.name])
    ]
    for i, name, typ in fields:
        table = table.set_column(i, name, table.column(i).cast(typ))
    return table


def _check_finite(where: str, table: pa.Table) -> None:
    """Every value of the numeric frame columns is finite (NaN allowed where ``UNRECORDED_AS_NAN``); the
    error names the column and first bad row."""
    for name in FINITE_COLUMNS:
        if name not in table.column_names:
            continue
        col = table.column(name).combine_chunks()
        values = arrow.to_numpy(col.flatten() if pa.types.is_list(col.type) else col).astype(np.float64)
        wrong = np.isinf(values) if name in UNRECORDED_AS_NAN else ~np.isfinite(values)
        bad = np.flatnonzero(wrong)
        if len(bad):
            offsets = (
                arrow.to_numpy(col.offsets) - int(col.offsets[0].as_py())
                if pa.types.is_list(col.type)
                else None
            )
            row = int(bad[0]) if offsets is None else int(np.searchsorted(offsets, bad[0], side="right") - 1)
            raise ContractError(
                f"{where}: column {name!r}, row {row}: {float(values[bad[0]])} (frame values must be finite)"
            )


# Columns that describe an episode, not a frame: one value per episode.
EPISODE_CONSTANTS = ("success", "T", "instruction", "episode_seed", "init_index", "policy")
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _check_cells(where: str, table: pa.Table) -> None:
    """Every list column has one length in the shard (an action, state or sim-state vector per frame) and
    every image cell starts as a PNG does; the error names the column and first bad row. (Decoding every
    image is the feature stage's part, which names the episode and step of a broken one.) Arrow's buffers
    are read directly: pyarrow's scalars would import pandas into every short job."""
    import pyarrow.compute as pc

    for field in table.schema:
        col = table.column(field.name).combine_chunks()
        if not len(col):
            continue
        if col.null_count:
            raise ContractError(
                f"{where}: column {field.name!r}, row {int(np.flatnonzero(arrow.to_numpy(col.is_null()))[0])}: "
                f"an empty (null) cell"
            )
        if pa.types.is_list(field.type):
            lengths = arrow.to_numpy(pc.list_value_length(col))
            bad = np.flatnonzero(lengths != lengths[0])
            if len(bad):
                raise ContractError(
                    f"{where}: column {field.name!r}, row {int(bad[0])}: {int(lengths[bad[0]])} "
                    f"values where row 0 has {int(lengths[0])} (one vector length per shard)"
                )
        elif pa.types.is_binary(field.type) and (field.name == "image" or field.name.startswith("image_")):
            offsets = np.frombuffer(col.buffers()[1], np.int32)[col.offset : col.offset + len(col) + 1]
            data = (
                np.frombuffer(col.buffers()[2], np.uint8)
                if col.buffers()[2] is not None
                else np.zeros(0, np.uint8)
            )
            k = (
                len(PNG_SIGNATURE) + 18
            )  # the signature, then IHDR: length, type, width, height, depth, colour
            ok = np.diff(offsets) >= k
            heads = (
                data[np.minimum(offsets[:-1, None] + np.arange(k), max(len(data) - 1, 0))]
                if len(data)
                else np.zeros((len(col), k), np.uint8)
            )
            ok &= np.all(heads[:, :8] == np.frombuffer(PNG_SIGNATURE, np.uint8), axis=1)
            ok &= np.all(heads[:, 12:16] == np.frombuffer(b"IHDR", np.uint8), axis=1)
            bad = np.flatnonzero(~ok)
            if len(bad):
                raise ContractError(f"{where}: column {field.name!r}, row {int(bad[0])}: not a PNG image")
            # one frame size per shard, 8-bit RGB as rollouts write them (a PNG's IHDR, read without decoding)
            shape = heads[:, 16:26]
            odd = np.flatnonzero(np.any(shape != shape[0], axis=1) | (shape[:, 8] != 8) | (shape[:, 9] != 2))
            if len(odd):
                r = int(odd[0])
                w, h = (int.from_bytes(bytes(shape[r, i : i + 4]), "big") for i in (0, 4))
                w0, h0 = (int.from_bytes(bytes(shape[0, i : i + 4]), "big") for i in (0, 4))
                raise ContractError(
                    f"{where}: column {field.name!r}, row {r}: a {w}x{h} PNG of bit depth "
                    f"{shape[r, 8]} and colour type {shape[r, 9]}, where frames are {w0}x{h0} 8-bit "
                    f"RGB (colour type 2)"
                )


def rollout_identity(table: pa.Table, where: str = "rollout table") -> dict[str, Any]:
    """What a rollout table is: its identity record (suite, task, block, episode ids, gamma, config_sha) where
    its metadata has one, checked against its columns; else derived from the columns it has (a table
    rewritten by another tool keeps its rows, not its metadata)."""
    record = dict(identity_of(table.schema.metadata) or {})
    derived: dict[str, Any] = {}
    for name in ("suite", "task", "block"):
        if name in table.column_names and table.num_rows:
            values = table.column(name).unique().to_pylist()
            if len(values) != 1:
                raise IdentityError(
                    f"{where}: column {name!r} holds {sorted(map(str, values))}: a rollout shard is "
                    f"one {name}"
                )
            derived[name] = values[0]
    if (
        "episode_id" in table.column_names and table.num_rows
    ):  # an empty shard is refused as such by its reader
        derived["episode_ids"] = table.column("episode_id").unique().to_pylist()
    if "episode_ids" in record and "episode_ids" in derived:  # the same episodes, in whatever row order
        if sorted(record["episode_ids"]) == sorted(derived["episode_ids"]):
            derived["episode_ids"] = list(record["episode_ids"])
    check_identity(where, record, derived, "in its columns (its metadata disagrees with its rows)")
    return {**derived, **record}


def check_rollout_table(
    table: pa.Table | str | Path,
    gamma: float | None = None,
    columns: tuple[str, ...] | None = None,
    expect: dict[str, Any] | None = None,
) -> pa.Table:
    """Check columns, types and per-episode invariants of a rollout table; returns the table, equivalent types
    (string and large_string, ...) cast to the contract's.

    Invariants: (episode_id, t) unique, t runs 0..T-1 within each episode, T and success are constant per
    episode, value_mc, progress and time_to_go follow their definitions, and action, reward, proprio,
    object_state and sim_state are finite. ``gamma``: the discount the reader works under (the shard's own, from
    its metadata, where not given; a shard written under another gamma is refused). Identity: what the file's
    path names in the DAG's layout (suite, task, block) and ``expect``, against the file's identity record and
    columns. ``columns`` limits the check (and a file's read) to those columns, e.g. ``LABEL_COLUMNS`` for a
    stage that reads the labels only. Errors name the file, column or field, and first bad row.
    """
    where = "rollout table"
    claimed: dict[str, Any] = {}
    if not isinstance(table, pa.Table):
        path = Path(table)
        if not path.exists():
            raise ContractError(f"no rollout table at {path}")
        where = str(path)
        claimed = parse_result("rollout_shard", path) or parse_result("demo_shard", path) or {}
        present = set(parquet.schema(path).names)  # a missing column is a contract problem, reported below
        wanted = (
            None
            if columns is None
            else [c for c in dict.fromkeys([*columns, "suite", "task", "block"]) if c in present]
        )
        table = parquet.read_table(path, columns=wanted)
    expected = {k: v for k, v in ROLLOUT_COLUMNS.items() if columns is None or k in columns}
    problems = []
    for name, typ in expected.items():
        if name not in table.column_names:
            problems.append(f"missing column {name!r}")
        elif not _same_kind(table.schema.field(name).type, typ):
            problems.append(f"column {name!r} has type {table.schema.field(name).type}, expected {typ}")
    if problems:
        raise ContractError(f"{where} breaks the rollout contract: " + "; ".join(problems))
    table = canonical_types(table)
    identity = rollout_identity(table, where)
    check_identity(
        where, identity, claimed, "is what its path names (a shard of another artifact copied here?)"
    )
    check_identity(where, identity, expect or {})
    meta_gamma = identity.get("gamma")
    if b"vlaprobe.gamma" in (table.schema.metadata or {}):
        plain = float(table.schema.metadata[b"vlaprobe.gamma"])
        if meta_gamma is not None and float(meta_gamma) != plain:
            raise IdentityError(
                f"{where}: its metadata says gamma {plain} (vlaprobe.gamma) and {meta_gamma} (its "
                f"identity record): rebuild it"
            )
        meta_gamma = plain
    if gamma is not None and meta_gamma is not None and float(meta_gamma) != float(gamma):
        raise IdentityError(
            f"{where}: written at gamma {meta_gamma} (its value_mc), but gamma {gamma} was asked "
            f"for (rollouts.gamma): rerun the rollouts under this config"
        )
    gamma = float(gamma if gamma is not None else meta_gamma if meta_gamma is not None else 0.99)
    _check_finite(where, table)
    _check_cells(where, table)
    if not {"episode_id", "t", "T"} <= set(expected):
        return table
    ids = arrow.to_numpy(table.column("episode_id"))
    t = arrow.to_numpy(table.column("t"))
    T = arrow.to_numpy(table.column("T"))
    has = set(expected)
    success = arrow.to_numpy(table.column("success")) if "success" in has else None
    constant = {c: arrow.to_numpy(table.column(c)) for c in EPISODE_CONSTANTS if c in table.column_names}
    value = arrow.to_numpy(table.column("value_mc")) if "value_mc" in has and success is not None else None
    for eid in np.unique(ids):
        rows = np.flatnonzero(ids == eid)
        n = len(rows)
        order = np.sort(t[rows])
        if not np.array_equal(order, np.arange(n)) or np.any(T[rows] != n):
            dup = order[np.flatnonzero(np.diff(order) == 0)]
            gap = np.flatnonzero(order != np.arange(n))
            what = (
                f"t = {int(dup[0])} appears twice"
                if len(dup)
                else f"t = {int(order[gap[0]])} where {int(gap[0])} belongs"
                if len(gap)
                else f"T is not {n} (its frame count)"
            )
            raise ContractError(
                f"{where}: episode {eid}: frames must be t = 0..T-1 once each ({what}; "
                f"first row {int(rows[0])})"
            )
        for name, values in constant.items():
            if len(set(values[rows].tolist())) != 1:
                other = rows[np.flatnonzero(values[rows] != values[rows[0]])[0]]
                raise ContractError(
                    f"{where}: episode {eid}: column {name!r} must be constant within an "
                    f"episode (row {int(other)} differs from row {int(rows[0])})"
                )
        if value is not None:
            tt = t[rows].astype(np.float64)
            expect = gamma ** (n - 1 - tt) if success[rows][0] else np.zeros(n)
            bad = np.flatnonzero(~np.isclose(value[rows], expect, rtol=1e-12, atol=0))
            if len(bad):
                k = rows[bad[0]]
                raise ContractError(
                    f"{where}: column 'value_mc', row {int(k)} (episode {eid}, t = {int(t[k])}): "
                    f"{value[k]!r}, expected {expect[bad[0]]!r} (gamma**(T-1-t) on success, 0 on "
                    f"failure; gamma={gamma}, success={bool(success[rows][0])})"
                )
    for name, expect in (("progress", t / np.maximum(T, 1)), ("time_to_go", (T - t) / np.maximum(T, 1))):
        if name in has:
            bad = np.flatnonzero(~np.isclose(arrow.to_numpy(table.column(name)), expect, rtol=1e-12, atol=0))
            if len(bad):
                raise ContractError(
                    f"{where}: column {name!r}, row {int(bad[0])}: does not follow its definition"
                )
    return table


def check_unique_episodes(identities: dict[str, dict[str, Any]]) -> None:
    """Episode ids are unique across the rollout shards one job reads (path -> ``rollout_identity``): a shard
    read twice, or copied to a second path, would count its episodes twice."""
    seen: dict[str, str] = {}
    for path, ident in identities.items():
        for eid in ident.get("episode_ids", []):
            if eid in seen:
                raise IdentityError(
                    f"{path}: episode {eid!r} is also in {seen[eid]} (episode ids must be unique "
                    f"across the shards a job reads: a shard given twice or copied?)"
                )
            seen[eid] = path


def rollout_ref(identity: dict[str, Any]) -> dict[str, Any]:
    """The part of a rollout shard's identity that the shards computed from it record (``rollout`` in theirs):
    suite, task, block, a hash of its episode ids and, where it has one, the hash of its settings."""
    ref = {k: identity[k] for k in ("suite", "task", "block", "config_sha") if k in identity}
    if "episode_ids" in identity:
        ref["episodes_sha"] = config_sha(sorted(identity["episode_ids"]))
    return ref


def feature_identity(
    path: str | Path,
    table: pa.Table | None = None,
    expect: dict[str, Any] | None = None,
    rollout: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """A feature or goal-swap shard's identity record, checked against what its path names in the DAG's layout
    (stage, backbone, layer, suite, task, block), against ``expect`` and, given the identity of the rollout
    shard it is read beside, against that shard (a feature shard of an older or another rollout shard is
    refused). Shards without a record (older or rewritten files) are checked by their other metadata."""
    meta = (table.schema if table is not None else parquet.schema(path)).metadata or {}
    record = dict(identity_of(meta) or {})
    if not record and b"vlaprobe.backbone" in meta:
        record = {"backbone": meta[b"vlaprobe.backbone"].decode(), "layer": meta[b"vlaprobe.layer"].decode()}
    check_identity(
        path,
        record,
        parse_result("feature_shard", path) or {},
        "is what its path names (a shard of another artifact copied here?)",
    )
    check_identity(path, record, expect or {})
    if rollout is not None and "rollout" in record:
        check_identity(
            path,
            record["rollout"],
            rollout_ref(rollout),
            "in the rollout shard it is read beside (computed from another rollout shard: rebuild it)",
        )
    return record


def check_feature_shard(
    feature: str | Path, rollout: str | Path, expect: dict[str, Any] | None = None
) -> pa.Table:
    """A feature shard has the rollout's (episode_id, t) rows in order, finite float32 features of the
    dimension its metadata states, backbone/layer/dim metadata and the identity ``expect`` asks for (and its
    path names, and its rollout shard's); returns the feature table."""
    table = parquet.read_table(feature)
    ref = check_rollout_table(rollout, columns=("episode_id", "t"))
    feature_identity(feature, table, expect, rollout_identity(ref, str(rollout)))
    meta = table.schema.metadata or {}
    for key in (b"vlaprobe.backbone", b"vlaprobe.layer", b"vlaprobe.dim"):
        if key not in meta:
            raise ContractError(f"{feature}: metadata lacks {key.decode()}")
    typ = table.schema.field("feature").type if "feature" in table.column_names else None
    dim = int(meta[b"vlaprobe.dim"])
    if not (
        isinstance(typ, pa.FixedSizeListType) and typ.list_size == dim and typ.value_type == pa.float32()
    ):
        raise ContractError(f"{feature}: 'feature' must be fixed_size_list<float32>[{dim}], got {typ}")
    if not (
        table.column("episode_id").equals(ref.column("episode_id"))
        and table.column("t").equals(ref.column("t"))
    ):
        raise ContractError(f"{feature}: rows are not the rollout shard's (episode_id, t) rows in order")
    values = arrow.to_numpy(table.column("feature").combine_chunks().flatten())
    if not np.all(np.isfinite(values)):
        raise ContractError(f"{feature}: features contain NaN or inf")
    return table
