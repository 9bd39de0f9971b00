"""Feature shards: one backbone over one rollout shard, one Parquet file per layer, rows 1:1 with frames.

The rollout shard is streamed in batches of ``batch_size`` frames (only the columns the backbone reads),
so a job never holds a whole run's images. Each layer's shard has ``episode_id``, ``t`` and ``feature``
(fixed-size list of float32) in the rollout's row order, with backbone, kind, layer and dimension in the
file metadata; files appear atomically when the job finishes.
"""

from __future__ import annotations

import json
import logging
import os
import time
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from . import __version__
from .backbones import make_backbone

log = logging.getLogger(__name__)


def feature_table(ids: pa.Array, t: pa.Array, feats: np.ndarray) -> pa.Table:
    feats = np.ascontiguousarray(feats, dtype=np.float32)
    flat = pa.array(feats.reshape(-1), type=pa.float32())
    return pa.table({"episode_id": ids, "t": t,
                     "feature": pa.FixedSizeListArray.from_arrays(flat, feats.shape[1])})


def run_feature_shard(backbone: dict[str, Any], rollout: str, outputs: dict[str, str],
                      batch_size: int = 64, threads: int = 1) -> dict[str, Any]:
    """Extract ``backbone`` features of every frame of ``rollout`` into ``outputs`` (layer -> path).

    ``threads`` (the rule's ``threads``) bounds the intra-op threads of backbones that run a model.
    """
    bb = make_backbone(backbone)
    if hasattr(bb, "set_threads"):
        bb.set_threads(threads)
    missing = set(bb.layers) ^ set(outputs)
    if missing:
        raise ValueError(f"outputs must name exactly the layers {list(bb.layers)}; mismatch: {sorted(missing)}")
    src = pq.ParquetFile(rollout)
    n_rows = src.metadata.num_rows
    writers: dict[str, pq.ParquetWriter] = {}
    tmps = {layer: Path(p).with_name(f".{Path(p).name}.tmp-{os.getpid()}") for layer, p in outputs.items()}
    done, t_model, t0 = 0, 0.0, time.perf_counter()
    try:
        for batch in src.iter_batches(batch_size=batch_size, columns=["episode_id", "t", *bb.columns]):
            frames = pa.Table.from_batches([batch])
            t1 = time.perf_counter()
            feats = bb.extract(frames)
            t_model += time.perf_counter() - t1
            for layer, x in feats.items():
                if x.shape[0] != frames.num_rows or not np.all(np.isfinite(x)):
                    raise ValueError(f"{bb.spec.name}/{layer}: features must be finite, one row per frame")
                table = feature_table(frames.column("episode_id").combine_chunks(),
                                      frames.column("t").combine_chunks(), x)
                if layer not in writers:
                    meta = {"vlaprobe.version": __version__, "vlaprobe.backbone": bb.spec.name,
                            "vlaprobe.kind": bb.spec.kind, "vlaprobe.layer": layer,
                            "vlaprobe.dim": str(x.shape[1]), "vlaprobe.oracle": json.dumps(bb.oracle),
                            "vlaprobe.options": json.dumps(bb.spec.options, sort_keys=True),
                            "vlaprobe.rollout_rows": str(n_rows)}
                    Path(outputs[layer]).parent.mkdir(parents=True, exist_ok=True)
                    writers[layer] = pq.ParquetWriter(tmps[layer], table.schema.with_metadata(meta),
                                                      compression="zstd")
                writers[layer].write_table(table)
            done += frames.num_rows
            log.info("%s: %d/%d frames (%.0f frames/s)", bb.spec.name, done, n_rows,
                     done / max(time.perf_counter() - t0, 1e-9))
        for w in writers.values():
            w.close()
        for layer, path in outputs.items():
            os.replace(tmps[layer], path)
    finally:
        for tmp in tmps.values():
            tmp.unlink(missing_ok=True)
    wall = time.perf_counter() - t0
    log.info("%s: wrote %d layer shard(s) of %d frames in %.1f s (%.1f s in the backbone)", bb.spec.name,
             len(outputs), n_rows, wall, t_model)
    return {"frames": n_rows, "wall_s": wall, "model_s": t_model}
