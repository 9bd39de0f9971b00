"""Feature shards: one backbone over one rollout shard, one Parquet file per layer, rows 1:1 with frames.

The rollout shard is streamed in batches of ``batch_size`` frames (only the columns the backbone reads),
so a job never holds a whole run's images. Each layer's shard has ``episode_id``, ``t`` and ``feature``
(fixed-size list of float32) in the rollout's row order, with backbone, kind, layer and dimension in the
file metadata; files appear atomically when the job finishes.

Goal-swap shards (the paper's goal-swap diagnostic) recompute a seeded subset of frames with every other
instruction of the suite, beside the same frames with their own instruction, batched alike: for a
vision-only backbone the two are bit-identical, the negative control.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__, seeds
from .backbones import make_backbone, takes_instruction
from .storage import arrow, parquet
from .storage.atomic import atomic_outputs
from .storage.contracts import (
    FINITE_COLUMNS,
    LABEL_COLUMNS,
    ContractError,
    canonical_types,
    check_rollout_table,
    feature_identity,
    rollout_identity,
    rollout_ref,
)
from .storage.frames import FrameImageError
from .storage.identity import config_sha, identity_metadata

log = logging.getLogger(__name__)


def feature_column(feats: np.ndarray) -> pa.FixedSizeListArray:
    """An (n, d) float32 matrix as a fixed-size-list<float32>[d] column."""
    feats = np.ascontiguousarray(feats, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(arrow.array(feats.reshape(-1), pa.float32()), feats.shape[1])


def feature_table(ids: pa.Array, t: pa.Array, feats: np.ndarray) -> pa.Table:
    return pa.table({"episode_id": ids, "t": t, "feature": feature_column(feats)})


@dataclass(frozen=True)
class _Source:
    """The rollout shard a feature job reads: its file, row count and identity, and the identity fields every
    shard the job writes shares (stage, suite, task, block, backbone, its ``rollout_ref``, the settings hash)."""

    file: pq.ParquetFile
    n_rows: int
    identity: dict[str, Any]
    base: dict[str, Any]


def _open(
    backbone: dict[str, Any],
    rollout: str,
    outputs: dict[str, str],
    threads: int,
    embeddings: str | None = None,
    stage: str = "features",
    settings: dict[str, Any] | None = None,
    expect: dict[str, Any] | None = None,
):
    """The backbone (threads set; stored instruction ``embeddings`` preloaded; outputs checked against its
    layers) and the rollout shard (``_Source``; its identity checked against its path and ``expect``)."""
    bb = make_backbone(backbone)
    if hasattr(bb, "set_threads"):
        bb.set_threads(threads)
    if embeddings:
        preload_instruction_embeddings(bb, embeddings, threads)
    missing = set(bb.layers) ^ set(outputs)
    if missing:
        raise ValueError(
            f"outputs must name exactly the layers {list(bb.layers)}; mismatch: {sorted(missing)}"
        )
    # before any work: the frames' keys and labels, and the numeric columns the backbone reads (a NaN in
    # them named by column and row)
    columns = LABEL_COLUMNS + tuple(c for c in bb.columns if c in FINITE_COLUMNS)
    identity = rollout_identity(check_rollout_table(rollout, columns=columns, expect=expect), rollout)
    src = parquet.open_file(rollout)
    if src.metadata.num_rows == 0:
        raise ContractError(f"{rollout}: empty rollout shard (0 frames)")
    ref = rollout_ref(identity)
    base = {
        "artifact": f"{stage}_shard",
        "stage": stage,
        **{k: ref[k] for k in ("suite", "task", "block") if k in ref},
        "backbone": bb.spec.name,
        "rollout": ref,
        "config_sha": config_sha({"backbone": backbone, "layers": list(bb.layers), **(settings or {})}),
    }
    return bb, _Source(src, src.metadata.num_rows, identity, base)


def _metadata(bb, layer: str, dim: int, source: _Source, **extra: str) -> dict[str, str]:
    return {
        **identity_metadata({**source.base, "layer": layer, "dim": int(dim)}),
        "vlaprobe.version": __version__,
        "vlaprobe.backbone": bb.spec.name,
        "vlaprobe.kind": bb.spec.kind,
        "vlaprobe.layer": layer,
        "vlaprobe.dim": str(dim),
        "vlaprobe.oracle": json.dumps(bb.oracle),
        "vlaprobe.options": json.dumps(bb.spec.options, sort_keys=True),
        "vlaprobe.rollout_rows": str(source.n_rows),
        **extra,
    }


def _layout(bb, layer: str, src: pq.ParquetFile) -> dict[str, str]:
    """Column names of a layer that documents them (the oracle's ``goal`` and ``relative`` layers), as shard
    metadata."""
    names = (src.schema_arrow.metadata or {}).get(b"vlaprobe.object_state")
    cols = bb.layer_names(layer, json.loads(names)) if hasattr(bb, "layer_names") and names else None
    return {"vlaprobe.feature_names": json.dumps(cols)} if cols else {}


def _extract(bb, frames: pa.Table, rollout: str) -> dict[str, np.ndarray]:
    """The backbone's features of ``frames``; a broken image cell fails naming the shard, episode and step."""
    try:
        return bb.extract(frames)
    except FrameImageError as exc:
        raise FrameImageError(f"{rollout}: {exc}") from None


def _check_finite(bb, layer: str, x: np.ndarray, n: int) -> None:
    if x.shape[0] != n or not np.all(np.isfinite(x)):
        raise ValueError(f"{bb.spec.name}/{layer}: features must be finite, one row per frame")


def _part_table(
    path: str, columns: list[str], what: str, kind: str, source: _Source, keys: pa.Table | None = None
) -> pa.Table:
    """A part backbone's stored shard (``columns``, and ``keys``' columns), refused unless a backbone of
    ``kind`` wrote it from the rollout shard this job reads and, given ``keys``, its rows are ``keys``' rows in
    order."""
    table = parquet.read_table(path, columns=[*(keys.column_names if keys is not None else []), *columns])
    feature_identity(path, table, {"stage": source.base["stage"]}, source.identity)
    wrote = (table.schema.metadata or {}).get(b"vlaprobe.kind", b"").decode()
    if wrote != kind:
        raise ContractError(f"{path}: a {wrote or 'foreign'} shard, not the {kind} {what} it is fused as")
    if keys is not None and not table.select(keys.column_names).equals(keys):
        raise ContractError(
            f"{path}: the rows of this {what} shard are not those of the shard it is fused with; rebuild it"
        )
    return table


def _matrix(table: pa.Table, column: str) -> np.ndarray:
    col = table.column(column).combine_chunks()
    return arrow.to_numpy(col.values).reshape(len(col), col.type.list_size)


def _fuses(bb) -> None:
    if not hasattr(bb, "fuse"):
        raise ValueError(
            f"backbone {bb.spec.name!r} ({bb.spec.kind}) is not built from parts; it takes no parts"
        )


def _fuse_feature_shard(
    bb, source: _Source, rollout: str, outputs: dict[str, str], parts: dict[str, Any], batch_size: int
) -> dict[str, Any]:
    """``run_feature_shard`` from the parts' stored shards: the same batches as extraction, each fused."""
    _fuses(bb)
    t0 = time.perf_counter()
    keys = parquet.read_table(rollout, columns=["episode_id", "t"])
    src, n_rows = source.file, source.n_rows
    text = _matrix(_part_table(parts["text"], ["feature"], "text part", "minilm", source, keys), "feature")
    bounds, lo = [], 0
    for batch in parquet.iter_batches(src, rollout, batch_size=batch_size, columns=["t"]):
        bounds.append((lo, batch.num_rows))  # extraction's own batches: the matmuls see the same shapes
        lo += batch.num_rows
    with atomic_outputs(outputs) as tmps:
        for layer in bb.layers:
            img = _matrix(
                _part_table(
                    parts["image"][layer],
                    ["feature"],
                    f"image part {layer}",
                    bb.image.spec.kind,
                    source,
                    keys,
                ),
                "feature",
            )
            writer = None
            for lo, n in bounds:
                x = bb.fuse(img[lo : lo + n], text[lo : lo + n])
                _check_finite(bb, layer, x, n)
                table = feature_table(
                    keys.column("episode_id").slice(lo, n).combine_chunks(),
                    keys.column("t").slice(lo, n).combine_chunks(),
                    x,
                )
                if writer is None:
                    meta = _metadata(bb, layer, x.shape[1], source, **_layout(bb, layer, src))
                    writer = parquet.writer(tmps[layer], table.schema.with_metadata(meta))
                writer.write_table(table)
            writer.close()
    wall = time.perf_counter() - t0
    log.info(
        "%s: fused %d layer shard(s) of %d frames from its parts' shards in %.1f s",
        bb.spec.name,
        len(outputs),
        n_rows,
        wall,
    )
    return {"frames": n_rows, "wall_s": wall, "model_s": 0.0}


def named_parts(inputs: Mapping[str, str], layers: list[str]) -> dict[str, Any] | None:
    """``parts`` from a rule's named inputs (``part_image_<i>`` per layer in order, ``part_text``), if any."""
    if "part_text" not in inputs:
        return None
    return {
        "image": {la: inputs[f"part_image_{i}"] for i, la in enumerate(layers)},
        "text": inputs["part_text"],
    }


def run_instruction_embeddings(
    backbone: dict[str, Any], instructions: Mapping[str, str], out: str, threads: int = 1
) -> dict[str, Any]:
    """Every instruction of ``instructions`` (task -> instruction) embedded alone by a sentence backbone
    (``minilm``), at ``out``: ``instruction``, ``embedding``. Once per text backbone and suite, so that its
    feature and goal-swap jobs read them (``embeddings=``) instead of each loading the model (seconds, 40
    jobs in the default run); they are the embeddings those jobs compute, bit for bit (each meets its
    strings one at a time), at the same ``threads``."""
    bb = make_backbone(backbone)
    text = _sentence_encoder(bb)
    bb.set_threads(threads)
    t0 = time.perf_counter()
    texts = sorted(set(instructions.values()))
    emb = text.embed_alone(texts)
    meta = {
        **identity_metadata(
            {
                "artifact": "instruction_embeddings",
                "backbone": bb.spec.name,
                "config_sha": config_sha({"backbone": backbone, "instructions": dict(instructions)}),
            }
        ),
        "vlaprobe.version": __version__,
        "vlaprobe.backbone": bb.spec.name,
        "vlaprobe.kind": bb.spec.kind,
        "vlaprobe.options": json.dumps(bb.spec.options, sort_keys=True),
        **_embedding_settings(bb, threads),
    }
    table = pa.table({"instruction": arrow.array(texts, pa.string()), "embedding": feature_column(emb)})
    with atomic_outputs({"out": out}) as tmp:
        parquet.write_table(table.replace_schema_metadata(meta), tmp["out"])
    log.info("%s: %d instructions embedded in %.1f s", bb.spec.name, len(texts), time.perf_counter() - t0)
    return {"instructions": len(texts), "wall_s": time.perf_counter() - t0}


def _sentence_encoder(bb):
    """The sentence encoder of a backbone that embeds the instruction alone (``minilm``)."""
    text = getattr(bb, "text", None)
    if text is None or hasattr(bb, "fuse") or tuple(bb.columns) != ("instruction",):
        raise ValueError(
            f"backbone {bb.spec.name!r} ({bb.spec.kind}) does not embed the instruction alone: "
            f"it takes no instruction embeddings"
        )
    return text


def _embedding_settings(bb, threads: int) -> dict[str, str]:
    """What decides a backbone's instruction embeddings, as table metadata: its sentence encoder's model as
    configured (None: the packaged default), device and torch threads. A ``minilm`` backbone and the text
    part of a ``goal_conditioned`` one with equal settings compute the same floats."""
    return {
        "vlaprobe.text_model": json.dumps(bb.spec.options.get("text_model")),
        "vlaprobe.device": bb.device,
        "vlaprobe.threads": str(threads),
    }


def preload_instruction_embeddings(bb, path: str, threads: int) -> None:
    """Give ``bb``'s sentence encoder (a ``minilm`` backbone's, or a ``goal_conditioned`` one's text part)
    the embeddings ``run_instruction_embeddings`` stored at ``path``: refused where another model or device
    computed them; left unread (the job embeds its instructions itself, alone, as before) where another
    thread count did, which torch's kernels may round differently (Snakemake can run a rule at fewer threads
    than it asks for, and threads do not rerun the table), or a table older than these settings."""
    text = getattr(bb, "text", None)
    if text is None or not hasattr(text, "preload"):
        raise ValueError(
            f"backbone {bb.spec.name!r} ({bb.spec.kind}) embeds no instruction: it takes no "
            f"instruction embeddings"
        )
    table = parquet.read_table(path)
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    differ = sorted(k for k, v in _embedding_settings(bb, threads).items() if meta.get(k) != v)
    refused = [k for k in differ if k in meta and k != "vlaprobe.threads"]
    if refused:
        raise ContractError(
            f"{path}: instruction embeddings of other settings ({', '.join(refused)}) than "
            f"backbone {bb.spec.name!r}; rebuild it"
        )
    if differ:
        log.warning(
            "%s: embedded at other settings (%s) than this job's (%d thread(s)): embedding its "
            "instructions itself",
            path,
            ", ".join(f"{k}={meta.get(k)}" for k in differ),
            threads,
        )
        return
    text.preload(dict(zip(table.column("instruction").to_pylist(), _matrix(table, "embedding"))))


def run_feature_shard(
    backbone: dict[str, Any],
    rollout: str,
    outputs: dict[str, str],
    batch_size: int = 64,
    threads: int = 1,
    parts: dict[str, Any] | None = None,
    embeddings: str | None = None,
    expect: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Extract ``backbone`` features of every frame of ``rollout`` into ``outputs`` (layer -> path).

    ``threads`` (the rule's ``threads``) bounds the intra-op threads of backbones that run a model.
    ``parts`` (a backbone built from others, e.g. ``goal_conditioned``): the shards of this rollout that its
    parts' own backbones wrote, ``{"image": {layer: path}, "text": path}``, which it fuses instead of running
    both encoders again (bit-identical where the parts' settings equal its own: ``config.composite_parts``).
    ``embeddings`` (a ``minilm`` backbone): ``run_instruction_embeddings``' table, read instead of loading
    the model (an instruction missing from it is embedded here, alone, as the table's were). ``expect``: the
    rollout shard's identity fields the caller asks for (a rule's suite, task and block wildcards).
    """
    bb, source = _open(
        backbone, rollout, outputs, threads, embeddings, "features", {"batch_size": batch_size}, expect
    )
    src, n_rows = source.file, source.n_rows
    if parts:
        return _fuse_feature_shard(bb, source, rollout, outputs, parts, batch_size)
    writers: dict[str, pq.ParquetWriter] = {}
    done, t_model, t0 = 0, 0.0, time.perf_counter()
    with atomic_outputs(outputs) as tmps:
        for batch in parquet.iter_batches(
            src, rollout, batch_size=batch_size, columns=["episode_id", "t", *bb.columns]
        ):
            frames = canonical_types(
                pa.Table.from_batches([batch]).replace_schema_metadata(src.schema_arrow.metadata)
            )
            t1 = time.perf_counter()
            feats = _extract(bb, frames, rollout)
            t_model += time.perf_counter() - t1
            for layer, x in feats.items():
                _check_finite(bb, layer, x, frames.num_rows)
                table = feature_table(
                    frames.column("episode_id").combine_chunks(), frames.column("t").combine_chunks(), x
                )
                if layer not in writers:
                    meta = _metadata(bb, layer, x.shape[1], source, **_layout(bb, layer, src))
                    writers[layer] = parquet.writer(tmps[layer], table.schema.with_metadata(meta))
                writers[layer].write_table(table)
            done += frames.num_rows
            log.info(
                "%s: %d/%d frames (%.0f frames/s)",
                bb.spec.name,
                done,
                n_rows,
                done / max(time.perf_counter() - t0, 1e-9),
            )
        for w in writers.values():
            w.close()
    wall = time.perf_counter() - t0
    log.info(
        "%s: wrote %d layer shard(s) of %d frames in %.1f s (%.1f s in the backbone)",
        bb.spec.name,
        len(outputs),
        n_rows,
        wall,
        t_model,
    )
    return {"frames": n_rows, "wall_s": wall, "model_s": t_model}


def goal_swap_rows(n_rows: int, frames: int, seed: int, task: str, block: int) -> np.ndarray:
    """Sorted row indices of the frames a goal-swap shard recomputes: seeded by (seed, task, block)."""
    rng = seeds.generator(seed, seeds.name_key("goal_swap"), seeds.name_key(task), block)
    return np.sort(rng.choice(n_rows, size=min(frames, n_rows), replace=False))


GOAL_SWAP_KEYS = ["episode_id", "t", "task", "swap_task", "swap_instruction"]


def _goal_swap_metadata(
    bb, layer: str, table: pa.Table, source: _Source, frames: int, seed: int
) -> dict[str, str]:
    return _metadata(
        bb,
        layer,
        table.schema.field("feature").type.list_size,
        source,
        **{
            "vlaprobe.goal_swap.frames": str(frames),
            "vlaprobe.goal_swap.seed": str(seed),
            "vlaprobe.goal_swap.takes_instruction": json.dumps(takes_instruction(bb)),
        },
    )


def _fuse_goal_swap_shard(
    bb,
    source: _Source,
    outputs: dict[str, str],
    parts: dict[str, Any],
    frames: set,
    swaps: set,
    seed: int,
    batch_size: int,
) -> dict[str, Any]:
    """``run_goal_swap_shard`` from the parts' goal-swap shards: the image part's features of each frame (its
    own instruction's, which a vision-only part keeps under every swap) fused with the text part's swapped
    and own instruction embeddings, in the blocks extraction uses (one swap of one batch of frames)."""
    _fuses(bb)
    t0 = time.perf_counter()
    text = _part_table(
        parts["text"], [*GOAL_SWAP_KEYS, "feature", "feature_orig"], "text part", "minilm", source
    )
    keys = text.select(GOAL_SWAP_KEYS)
    if (
        set(zip(keys.column("episode_id").to_pylist(), keys.column("t").to_pylist())) != frames
        or set(keys.column("swap_task").to_pylist()) != swaps
    ):
        raise ContractError(
            f"{parts['text']}: not the goal-swap frames and swaps of these settings; rebuild it"
        )
    swapped, own = _matrix(text, "feature"), _matrix(text, "feature_orig")
    swap = keys.column("swap_task").to_pylist()
    blocks, lo = [], 0
    for i in range(1, len(swap) + 1):  # runs of one swap task, at most one extraction batch each
        if i == len(swap) or swap[i] != swap[lo] or i - lo == batch_size:
            blocks.append((lo, i - lo))
            lo = i
    with atomic_outputs(outputs) as tmps:
        for layer in bb.layers:
            img = _matrix(
                _part_table(
                    parts["image"][layer],
                    ["feature_orig"],
                    f"image part {layer}",
                    bb.image.spec.kind,
                    source,
                    keys,
                ),
                "feature_orig",
            )
            fused = [
                (bb.fuse(img[lo : lo + n], swapped[lo : lo + n]), bb.fuse(img[lo : lo + n], own[lo : lo + n]))
                for lo, n in blocks
            ]
            for (lo, n), (x, x0) in zip(blocks, fused, strict=True):
                _check_finite(bb, layer, x, n)
            table = keys.append_column(
                "feature", feature_column(np.concatenate([x for x, _ in fused]))
            ).append_column("feature_orig", feature_column(np.concatenate([x0 for _, x0 in fused])))
            meta = _goal_swap_metadata(bb, layer, table, source, len(frames), seed)
            parquet.write_table(table.replace_schema_metadata(meta), tmps[layer])
    wall = time.perf_counter() - t0
    log.info(
        "%s goal swap: fused %d rows from its parts' shards in %.1f s", bb.spec.name, keys.num_rows, wall
    )
    return {"frames": len(frames), "swaps": len(set(swap)), "wall_s": wall}


def run_goal_swap_shard(
    backbone: dict[str, Any],
    rollout: str,
    outputs: dict[str, str],
    instructions: dict[str, str],
    frames: int = 8,
    seed: int = 0,
    batch_size: int = 64,
    threads: int = 1,
    parts: dict[str, Any] | None = None,
    embeddings: str | None = None,
    expect: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Features of a seeded subset of ``rollout``'s frames under every other task's instruction.

    ``instructions`` maps each task of the suite to its instruction. Each output row is one (frame,
    swap task): ``episode_id``, ``t``, ``task``, ``swap_task``, ``swap_instruction``, ``feature`` (under
    the swapped instruction) and ``feature_orig`` (the frame's own instruction, in a batch of the same frames).
    ``parts``: as for ``run_feature_shard``, the parts' goal-swap shards of this rollout; ``embeddings`` too.
    """
    settings = {"batch_size": batch_size, "instructions": dict(instructions), "frames": frames, "seed": seed}
    bb, source = _open(backbone, rollout, outputs, threads, embeddings, "goal_swap", settings, expect)
    src, n_rows = source.file, source.n_rows
    head = (
        parquet.read_table(rollout, columns=["task", "block"]).slice(0, 1).to_pylist()
    )  # _open refused 0 rows
    task, block = head[0]["task"], int(head[0]["block"])
    if task not in instructions:
        raise ValueError(
            f"{rollout}: task {task!r} not among the suite's instructions {sorted(instructions)}"
        )
    rows = goal_swap_rows(n_rows, frames, seed, task, block)
    if parts:
        picked = parquet.read_table(rollout, columns=["episode_id", "t"]).take(arrow.array(rows))
        return _fuse_goal_swap_shard(
            bb,
            source,
            outputs,
            parts,
            set(zip(*picked.to_pydict().values())),
            set(instructions) - {task},
            seed,
            batch_size,
        )
    cols = list(dict.fromkeys(["episode_id", "t", "task", "instruction", *bb.columns]))
    picked, start = [], 0
    for batch in parquet.iter_batches(src, rollout, batch_size=256, columns=cols):
        local = rows[(rows >= start) & (rows < start + batch.num_rows)] - start
        if len(local):
            picked.append(canonical_types(pa.Table.from_batches([batch])).take(arrow.array(local)))
        start += batch.num_rows
    subset = (
        pa.concat_tables(picked) if picked else pa.Table.from_batches([], schema=src.schema_arrow)
    ).replace_schema_metadata(src.schema_arrow.metadata)
    swaps = [(name, text) for name, text in instructions.items() if name != task]
    per_layer: dict[str, list[pa.Table]] = {layer: [] for layer in bb.layers}
    step, t0 = batch_size, time.perf_counter()
    for lo in range(0, subset.num_rows, step):
        part = subset.slice(lo, step)
        n = part.num_rows
        keys = {name: part.column(name).combine_chunks() for name in ("episode_id", "t", "task")}
        own = _extract(bb, part, rollout)
        for swap_task, swap_text in swaps:
            swapped = part.set_column(
                part.schema.get_field_index("instruction"),
                "instruction",
                arrow.array([swap_text] * n, pa.string()),
            )
            feats = _extract(bb, swapped, rollout)  # same frames, same batch shape: only the goal differs
            for layer, x in feats.items():
                _check_finite(bb, layer, x, n)
                per_layer[layer].append(
                    pa.table(
                        {
                            **keys,
                            "swap_task": arrow.array([swap_task] * n, pa.string()),
                            "swap_instruction": arrow.array([swap_text] * n, pa.string()),
                            "feature": feature_column(x),
                            "feature_orig": feature_column(own[layer]),
                        }
                    )
                )
        log.info("%s goal swap: %d/%d frames x %d swaps", bb.spec.name, lo + n, subset.num_rows, len(swaps))
    with atomic_outputs(outputs) as tmps:
        for layer in outputs:
            table = pa.concat_tables(per_layer[layer])
            meta = _goal_swap_metadata(bb, layer, table, source, len(rows), seed)
            parquet.write_table(table.replace_schema_metadata(meta), tmps[layer])
    wall = time.perf_counter() - t0
    log.info("%s goal swap: %d frames x %d swaps in %.1f s", bb.spec.name, len(rows), len(swaps), wall)
    return {"frames": int(len(rows)), "swaps": len(swaps), "wall_s": wall}
