"""Rollout shards as LeRobot datasets and back, through LeRobot's own dataset API (the `vla` environment).

`export_lerobot` writes the frames of rollout shards as one LeRobotDataset (camera images as videos; action,
state, task string, outcome and Monte-Carlo value as per-frame features), so LeRobot's viewer and training
scripts read our rollouts. `import_lerobot` reads a LeRobot dataset with an outcome label back into rollout
shards, so episodes recorded elsewhere enter the offline stages (features, probes, controls) without
re-simulating. A dataset exported here round-trips: every non-image column of every shard comes back exactly.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from . import parquet, targets
from .atomic import atomic_outputs
from .contracts import ContractError, check_rollout_table, rollout_schema
from .frames import IMAGE_CONVENTION, decode_png, encode_png
from .rollouts import episode_id

log = logging.getLogger(__name__)

FPS = 20  # LIBERO's control frequency (robosuite control_freq 20): one frame per environment step
SIDECAR = "meta/vlaprobe.json"  # our shards' key-value metadata, beside LeRobot's own meta files
FORMAT = 1
IMAGE_FEATURE = "observation.images.{camera}"

# Our columns kept as LeRobot features: column -> (feature, dtype). Vectors keep their length per frame;
# scalars are (1,)-shaped features, LeRobot's convention. t, T, progress and time_to_go are not stored:
# they follow from the frame index and the episode length, as the contract defines them.
VECTORS = {
    "action": ("action", "float32"),
    "proprio": ("observation.state", "float32"),
    "object_state": ("observation.environment_state", "float32"),
    "sim_state": ("vlaprobe.sim_state", "float64"),
}
SCALARS = {
    "reward": ("next.reward", "float32"),
    "success": ("success", "bool"),
    "value_mc": ("value_mc", "float64"),
    "init_index": ("vlaprobe.init_index", "int32"),
    "episode_seed": ("vlaprobe.episode_seed", "int64"),
    "episode_index": ("vlaprobe.episode_index", "int32"),
    "block": ("vlaprobe.block", "int32"),
    "step_s": ("vlaprobe.step_s", "float64"),
    "render_s": ("vlaprobe.render_s", "float64"),
}
STRINGS = {"episode_id": "vlaprobe.episode_id", "suite": "vlaprobe.suite", "task": "vlaprobe.task",
           "policy": "vlaprobe.policy"}


class LeRobotFormatError(ValueError):
    """A dataset or a set of shards that cannot be converted; the message says which file or feature."""


def _require_lerobot():
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as exc:
        raise LeRobotFormatError(
            "LeRobot datasets need the `vla` environment (Python >= 3.12, `pip install -e '.[vla]'`: "
            f"lerobot[dataset] 0.6.1): {exc}") from None
    return LeRobotDataset


def _image_columns(table: pa.Table) -> dict[str, str]:
    """camera -> its PNG column, the policy camera first (the shard's metadata names the cameras)."""
    meta = table.schema.metadata or {}
    if b"vlaprobe.cameras" in meta:
        cams = json.loads(meta[b"vlaprobe.cameras"])
    else:
        cams = ["agentview"] + [c[len("image_"):] for c in table.column_names if c.startswith("image_")]
    return {c: ("image" if i == 0 else f"image_{c}") for i, c in enumerate(cams)}


def _features(table: pa.Table, cams: dict[str, str]) -> dict[str, dict[str, Any]]:
    """The LeRobot feature spec of a shard: its cameras' image shape, its vectors' lengths."""
    first = {c: table.column(c)[0].as_py() for c in list(VECTORS) + list(cams.values())}
    feats: dict[str, dict[str, Any]] = {}
    for cam, col in cams.items():
        h, w, ch = decode_png(first[col]).shape
        feats[IMAGE_FEATURE.format(camera=cam)] = {"dtype": "video", "shape": (h, w, ch),
                                                   "names": ["height", "width", "channels"]}
    for col, (name, dtype) in VECTORS.items():
        feats[name] = {"dtype": dtype, "shape": (len(first[col]),), "names": None}
    for col, (name, dtype) in SCALARS.items():
        feats[name] = {"dtype": dtype, "shape": (1,), "names": None}
    for name in STRINGS.values():
        feats[name] = {"dtype": "string", "shape": (1,), "names": None}
    return feats


def _episodes(table: pa.Table) -> list[np.ndarray]:
    """Row indices of each episode of a shard in the shard's order, each sorted by t."""
    ids = table.column("episode_id").to_numpy(zero_copy_only=False)
    t = table.column("t").to_numpy()
    _, first = np.unique(ids, return_index=True)
    out = []
    for start in np.sort(first):
        rows = np.flatnonzero(ids == ids[start])
        out.append(rows[np.argsort(t[rows], kind="stable")])
    return out


def export_lerobot(shards: Sequence[str | Path], root: str | Path, repo_id: str = "vlaprobe/rollouts",
                   fps: int = FPS) -> dict[str, Any]:
    """Write the episodes of rollout ``shards`` as one LeRobot dataset at ``root`` (which must not exist).

    Every shard must have the same cameras, image size and vector lengths (LeRobot features are fixed-shape).
    The shards' own metadata goes to ``meta/vlaprobe.json`` so that :func:`import_lerobot` restores them.
    """
    LeRobotDataset = _require_lerobot()
    root = Path(root)
    if root.exists():
        raise LeRobotFormatError(f"{root} exists: export_lerobot writes a new dataset (remove it first)")
    if not shards:
        raise LeRobotFormatError("export_lerobot: no rollout shards given")
    t0 = time.perf_counter()
    tables = [check_rollout_table(p) for p in shards]
    cams = _image_columns(tables[0])
    feats = _features(tables[0], cams)
    for path, table in zip(shards, tables):
        other = _features(table, _image_columns(table))
        if other != feats:
            diff = sorted(k for k in set(feats) | set(other) if feats.get(k) != other.get(k))
            raise LeRobotFormatError(f"{path}: its cameras, image size or vector lengths differ from "
                                     f"{shards[0]}'s ({', '.join(diff)}); one dataset holds one shape")
    ds = LeRobotDataset.create(repo_id=repo_id, fps=fps, features=feats, root=root, robot_type="panda",
                               use_videos=True, video_backend="pyav")
    sidecar: dict[str, Any] = {"format": FORMAT, "fps": fps, "cameras": list(cams), "shards": []}
    episodes = frames = 0
    try:
        for path, table in zip(shards, tables):
            cols = {c: table.column(c).to_pylist() for c in table.column_names if c not in cams.values()}
            pngs = {cam: table.column(col) for cam, col in cams.items()}
            n_eps = 0
            for rows in _episodes(table):
                for r in rows:
                    frame: dict[str, Any] = {"task": cols["instruction"][r]}
                    for cam, col in pngs.items():
                        frame[IMAGE_FEATURE.format(camera=cam)] = decode_png(col[int(r)].as_py())
                    for col, (name, dtype) in VECTORS.items():
                        frame[name] = np.asarray(cols[col][r], dtype=dtype)
                    for col, (name, dtype) in SCALARS.items():
                        frame[name] = np.asarray([cols[col][r]], dtype=dtype)
                    for col, name in STRINGS.items():
                        frame[name] = cols[col][r]
                    ds.add_frame(frame)
                ds.save_episode()
                n_eps += 1
                frames += len(rows)
            episodes += n_eps
            meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
            sidecar["shards"].append({"source": str(path), "suite": cols["suite"][0], "task": cols["task"][0],
                                      "block": int(cols["block"][0]), "episodes": n_eps, "metadata": meta})
            log.info("exported %s: %d episodes (%d so far)", path, n_eps, episodes)
    finally:
        ds.finalize()
    (root / SIDECAR).write_text(json.dumps(sidecar, indent=1, sort_keys=True))
    wall_s = time.perf_counter() - t0
    log.info("wrote LeRobot dataset %s: %d episodes, %d frames from %d shards in %.1f s", root, episodes, frames,
             len(shards), wall_s)
    return {"root": str(root), "episodes": episodes, "frames": frames, "shards": len(shards), "wall_s": wall_s}


def _scalar(value) -> Any:
    """A (1,)-shaped feature cell as a Python scalar (LeRobot returns it as a 0-d or (1,) tensor)."""
    arr = np.asarray(value)
    return arr.reshape(-1)[0].item()


def _task_names(suite: str) -> dict[str, str]:
    """instruction -> LIBERO task name of ``suite`` (to name the tasks of a dataset recorded elsewhere)."""
    from .sim import get_task, list_tasks

    return {get_task(suite, name).instruction: name for name in list_tasks(suite)}


def _decode_episode(ds, ep: int, key: str, timestamps: list[float]) -> list[np.ndarray]:
    """The uint8 HxWx3 frames of one episode of video feature ``key``, by LeRobot's own decoder."""
    from lerobot.datasets.video_utils import decode_video_frames

    info = ds.meta.episodes[ep]
    start = info[f"videos/{key}/from_timestamp"]
    frames = decode_video_frames(ds.root / ds.meta.get_video_file_path(ep, key), [start + t for t in timestamps],
                                 ds.tolerance_s, "pyav", return_uint8=True)
    return [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in frames]


def import_lerobot(root: str | Path, shard_path: str, *, repo_id: str = "vlaprobe/rollouts",
                   suite: str | None = None, success_key: str = "success", gamma: float | None = None,
                   policy: str | None = None, overwrite: bool = False) -> list[Path]:
    """Write the episodes of the LeRobot dataset at ``root`` as rollout shards; returns their paths.

    ``shard_path`` is a template with ``{suite}``, ``{task}`` and ``{block}`` (the DAG's rollout layout, so
    the offline stages read the result in place). A dataset exported by :func:`export_lerobot` comes back
    shard for shard with its metadata. One recorded elsewhere needs ``suite`` (its task strings name the
    suite's tasks by instruction) and a per-frame outcome feature ``success_key`` (the episode succeeded if
    any frame says so, e.g. LeRobot's ``next.success``); its initial states and seeds are unknown (-1), it
    has no simulator state (nor object state without ``observation.environment_state``), and it lands in
    block 0 of each task. Existing shards are refused before any is
    written unless ``overwrite``; each is written whole or not at all.
    """
    LeRobotDataset = _require_lerobot()
    root = Path(root)
    if not (root / "meta" / "info.json").exists():
        raise LeRobotFormatError(f"no LeRobot dataset at {root} (meta/info.json is missing)")
    # PyAV bundles its FFmpeg; torchcodec (LeRobot's default decoder) needs system FFmpeg libraries.
    ds = LeRobotDataset(repo_id, root=root, video_backend="pyav")
    side = json.loads((root / SIDECAR).read_text()) if (root / SIDECAR).exists() else None
    feats = ds.features
    if success_key not in feats:
        raise LeRobotFormatError(f"{root}: no outcome feature {success_key!r} (features: {', '.join(sorted(feats))});"
                                 " name the per-frame success label with success_key")
    ours = side is not None and all(name in feats for name in STRINGS.values())
    if not ours and suite is None:
        raise LeRobotFormatError(f"{root} was not exported by vlaprobe: name its LIBERO suite (suite=...)")
    cams = side["cameras"] if side else [k[len("observation.images."):] for k in ds.meta.video_keys]
    if not cams:
        raise LeRobotFormatError(f"{root}: no video feature observation.images.<camera>")
    hf = ds.hf_dataset.with_format(None)
    ep_col = np.asarray(hf["episode_index"])
    names = _task_names(suite) if not ours else {}
    shard_meta = {(s["suite"], s["task"], s["block"]): s["metadata"] for s in side["shards"]} if side else {}
    groups: dict[tuple[str, str, int], list[dict[str, list]]] = {}
    per_task: dict[tuple[str, str], int] = {}
    for ep in range(ds.meta.total_episodes):
        rows = np.flatnonzero(ep_col == ep)
        if len(rows) == 0:
            continue
        rec = hf.select(rows.tolist()).to_dict()
        T = len(rows)
        order = np.argsort(rec["frame_index"], kind="stable")
        if not np.array_equal(np.asarray(rec["frame_index"])[order], np.arange(T)):
            raise LeRobotFormatError(f"{root}: episode {ep}: frame_index is not 0..{T - 1}")
        pick = lambda key: [rec[key][i] for i in order]  # noqa: E731
        instruction = ds.meta.tasks.iloc[int(rec["task_index"][0])].name
        if ours:
            ep_suite, task = _scalar_str(rec[STRINGS["suite"]][0]), _scalar_str(rec[STRINGS["task"]][0])
            block = _scalar(rec[SCALARS["block"][0]][0])
        else:
            if instruction not in names:
                raise LeRobotFormatError(f"{root}: episode {ep}: task {instruction!r} is no instruction of suite "
                                         f"{suite!r}")
            ep_suite, task, block = suite, names[instruction], 0
        meta = shard_meta.get((ep_suite, task, block), {})
        g = float(gamma if gamma is not None else meta.get("vlaprobe.gamma", 0.99))
        success = bool(any(_scalar(v) for v in pick(success_key)))
        cols: dict[str, list] = {
            "instruction": [instruction] * T, "t": list(range(T)), "T": [T] * T, "success": [success] * T,
            "progress": targets.progress(T).tolist(), "time_to_go": targets.time_to_go(T).tolist(),
        }
        if ours:
            for col, name in STRINGS.items():
                cols[col] = [_scalar_str(v) for v in pick(name)]
            for col, (name, _) in SCALARS.items():
                if col != "success":
                    cols[col] = [_scalar(v) for v in pick(name)]
            for col, (name, _) in VECTORS.items():
                cols[col] = [np.asarray(v).tolist() for v in pick(name)]
        else:
            index = per_task.setdefault((ep_suite, task), 0)
            per_task[(ep_suite, task)] = index + 1
            state = [np.asarray(v).tolist() for v in pick("observation.state")] if "observation.state" in feats \
                else [[] for _ in range(T)]
            cols |= {
                "episode_id": [episode_id(ep_suite, task, index)] * T, "suite": [ep_suite] * T, "task": [task] * T,
                "policy": [policy or f"lerobot:{ds.repo_id}"] * T, "init_index": [-1] * T, "episode_seed": [-1] * T,
                "value_mc": targets.value_mc(T, success, g).tolist(),
                "action": [np.asarray(v).tolist() for v in pick("action")],
                "reward": ([_scalar(v) for v in pick("next.reward")] if "next.reward" in feats else [math.nan] * T),
                "proprio": state, "object_state": ([np.asarray(v).tolist() for v in pick(VECTORS["object_state"][0])]
                                                   if VECTORS["object_state"][0] in feats else [[] for _ in range(T)]),
                "sim_state": [[] for _ in range(T)],
                "episode_index": [index] * T, "block": [0] * T, "step_s": [math.nan] * T, "render_s": [math.nan] * T,
            }
        stamps = [float(v) for v in pick("timestamp")]
        for i, cam in enumerate(cams):
            col = "image" if i == 0 else f"image_{cam}"
            key = IMAGE_FEATURE.format(camera=cam)
            cols[col] = [encode_png(f) for f in _decode_episode(ds, ep, key, stamps)]
        groups.setdefault((ep_suite, task, block), []).append(cols)
    outs = {key: Path(shard_path.format(suite=key[0], task=key[1], block=key[2])) for key in groups}
    existing = [str(p) for p in outs.values() if p.exists()]
    if existing and not overwrite:
        raise LeRobotFormatError(f"{existing[0]} exists ({len(existing)} rollout shard(s) would be replaced); "
                                 "pass overwrite (--force) to replace them")
    written = []
    for (ep_suite, task, block), parts in groups.items():
        meta = shard_meta.get((ep_suite, task, block)) or {
            "vlaprobe.gamma": repr(float(gamma if gamma is not None else 0.99)), "vlaprobe.cameras": json.dumps(cams),
            "vlaprobe.image_convention": f"as stored in {root} (assumed: {IMAGE_CONVENTION})",
        }
        meta = meta | {"vlaprobe.imported_from": str(root)}
        schema = rollout_schema(tuple(cams[1:])).with_metadata(meta)
        merged = {k: [v for p in parts for v in p[k]] for k in schema.names}
        table = pa.table({k: pa.array(merged[k], type=schema.field(k).type) for k in schema.names}, schema=schema)
        try:
            check_rollout_table(table)
        except ContractError as exc:
            raise LeRobotFormatError(f"{root}: {ep_suite}/{task} block {block}: {exc}") from None
        out = outs[(ep_suite, task, block)]
        with atomic_outputs({"shard": out}) as tmp:
            parquet.write_table(table, tmp["shard"])
        log.info("imported %s/%s block %d: %d episodes, %d frames -> %s", ep_suite, task, block, len(parts),
                 table.num_rows, out)
        written.append(out)
    return written


def _scalar_str(value) -> str:
    """A string feature cell (a plain string, or a one-element list)."""
    return value[0] if isinstance(value, (list, tuple)) else str(value)
