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
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from . import targets
from .rollouts import episode_id
from .storage import parquet
from .storage.atomic import atomic_outputs
from .storage.contracts import (
    LABEL_COLUMNS,
    ContractError,
    canonical_types,
    check_rollout_table,
    check_unique_episodes,
    rollout_identity,
    rollout_schema,
)
from .storage.frames import IMAGE_CONVENTION, decode_images, decode_png, encode_png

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
STRINGS = {
    "episode_id": "vlaprobe.episode_id",
    "suite": "vlaprobe.suite",
    "task": "vlaprobe.task",
    "policy": "vlaprobe.policy",
}
SHARD_KEY = ("suite", "task", "block")  # one rollout shard: one (suite, task, seed block)


class LeRobotFormatError(ValueError):
    """A dataset or a set of shards that cannot be converted; the message says which file or feature."""


def _require_lerobot():
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as exc:
        raise LeRobotFormatError(
            "LeRobot datasets need the `vla` environment (Python >= 3.12, `pip install -e '.[vla]'`: "
            f"lerobot[dataset] 0.6.1): {exc}"
        ) from None
    return LeRobotDataset


def is_lerobot_dataset(root: str | Path) -> bool:
    """Whether ``root`` holds a LeRobot dataset (its ``meta/info.json``)."""
    return (Path(root) / "meta" / "info.json").is_file()


def _image_columns(table: pa.Table) -> dict[str, str]:
    """camera -> its PNG column, the policy camera first (the shard's metadata names the cameras)."""
    meta = table.schema.metadata or {}
    if b"vlaprobe.cameras" in meta:
        cams = json.loads(meta[b"vlaprobe.cameras"])
    else:
        cams = ["agentview"] + [c[len("image_") :] for c in table.column_names if c.startswith("image_")]
    return {c: ("image" if i == 0 else f"image_{c}") for i, c in enumerate(cams)}


def _features(table: pa.Table, cams: dict[str, str]) -> dict[str, dict[str, Any]]:
    """The LeRobot feature spec of a shard: its cameras' image shape, its vectors' lengths (first row)."""
    first = {c: table.column(c)[0].as_py() for c in list(VECTORS) + list(cams.values())}
    feats: dict[str, dict[str, Any]] = {}
    for cam, col in cams.items():
        h, w, ch = decode_png(first[col]).shape
        feats[IMAGE_FEATURE.format(camera=cam)] = {
            "dtype": "video",
            "shape": (h, w, ch),
            "names": ["height", "width", "channels"],
        }
    for col, (name, dtype) in VECTORS.items():
        feats[name] = {"dtype": dtype, "shape": (len(first[col]),), "names": None}
    for col, (name, dtype) in SCALARS.items():
        feats[name] = {"dtype": dtype, "shape": (1,), "names": None}
    for name in STRINGS.values():
        feats[name] = {"dtype": "string", "shape": (1,), "names": None}
    return feats


def _shard_key(path: str | Path, table: pa.Table) -> tuple[str, str, int]:
    """The (suite, task, block) of a shard, which must be one (import writes one shard per key)."""
    keys = {tuple(v.values()) for v in table.select(list(SHARD_KEY)).to_pylist()}
    if len(keys) != 1:
        raise LeRobotFormatError(
            f"{path}: a rollout shard holds one (suite, task, block); found {sorted(keys)}"
        )
    suite, task, block = keys.pop()
    return suite, task, int(block)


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


def export_lerobot(
    shards: Sequence[str | Path],
    root: str | Path,
    repo_id: str = "vlaprobe/rollouts",
    fps: int = FPS,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Write the episodes of rollout ``shards`` as one LeRobot dataset at ``root``; returns a summary.

    Every shard must have the same cameras, image size and vector lengths (LeRobot features are fixed-shape:
    in a suite whose tasks differ in object or simulator state, export one task at a time), and each must
    be one (suite, task, block), no two alike. The dataset is written beside ``root`` and moved there when
    complete; an existing dataset at ``root`` is replaced only with ``overwrite`` (and anything else there
    never). The shards' own metadata goes to ``meta/vlaprobe.json``, so :func:`import_lerobot` restores them.
    """
    LeRobotDataset = _require_lerobot()
    root = Path(root)
    if root.exists() and not (overwrite and is_lerobot_dataset(root)):
        raise LeRobotFormatError(
            f"{root} exists"
            + ("" if is_lerobot_dataset(root) else " and is no LeRobot dataset")
            + ": export_lerobot writes a new dataset (overwrite replaces a dataset only)"
        )
    if not shards:
        raise LeRobotFormatError("export_lerobot: no rollout shards given")
    t0 = time.perf_counter()
    keys: dict[tuple[str, str, int], str] = {}
    identities: dict[str, dict[str, Any]] = {}
    for path in shards:  # the contract and the keys first, from the label columns: nothing is written yet
        checked = check_rollout_table(
            path, columns=LABEL_COLUMNS + SHARD_KEY
        )  # and the identity its path names
        identities[str(path)] = rollout_identity(checked, str(path))
        check_unique_episodes(identities)
        key = _shard_key(path, checked)
        if key in keys:
            raise LeRobotFormatError(
                f"{path} and {keys[key]} are both {'/'.join(map(str, key))}: one dataset holds "
                "each (suite, task, block) once"
            )
        keys[key] = str(path)
    tmp = root.with_name(f".{root.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    sidecar: dict[str, Any] = {"format": FORMAT, "fps": fps, "shards": []}
    episodes = frames = 0
    ds = feats = None
    try:
        for (suite, task, block), path in zip(keys, shards):  # one shard in memory at a time (checked above)
            table = canonical_types(parquet.read_table(path))
            cams = _image_columns(table)
            if feats is None:
                feats = _features(table, cams)
                sidecar["cameras"] = list(cams)
                ds = LeRobotDataset.create(
                    repo_id=repo_id,
                    fps=fps,
                    features=feats,
                    root=tmp,
                    robot_type="panda",
                    use_videos=True,
                    video_backend="pyav",
                )
            elif (other := _features(table, cams)) != feats:
                diff = sorted(k for k in set(feats) | set(other) if feats.get(k) != other.get(k))
                raise LeRobotFormatError(
                    f"{path}: its cameras, image size or vector lengths differ from "
                    f"{shards[0]}'s ({', '.join(diff)}); one dataset holds one shape"
                )
            cols = {c: table.column(c).to_pylist() for c in table.column_names if c not in cams.values()}
            images = {cam: decode_images(table, col) for cam, col in cams.items()}  # broken PNGs named by row
            eps = _episodes(table)
            for rows in eps:
                for r in rows:
                    frame: dict[str, Any] = {"task": cols["instruction"][r]}
                    for cam in cams:
                        frame[IMAGE_FEATURE.format(camera=cam)] = images[cam][r]
                    for col, (name, dtype) in VECTORS.items():
                        frame[name] = np.asarray(cols[col][r], dtype=dtype)
                    for col, (name, dtype) in SCALARS.items():
                        frame[name] = np.asarray([cols[col][r]], dtype=dtype)
                    for col, name in STRINGS.items():
                        frame[name] = cols[col][r]
                    ds.add_frame(frame)
                ds.save_episode()
                frames += len(rows)
            episodes += len(eps)
            meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
            sidecar["shards"].append(
                {
                    "source": str(path),
                    "suite": suite,
                    "task": task,
                    "block": block,
                    "episodes": len(eps),
                    "metadata": meta,
                }
            )
            log.info(
                "exported %s: %d episodes (%d of %d shards, %d episodes so far)",
                path,
                len(eps),
                len(sidecar["shards"]),
                len(shards),
                episodes,
            )
        ds.finalize()
        (tmp / SIDECAR).write_text(json.dumps(sidecar, indent=1, sort_keys=True))
        if root.exists():
            shutil.rmtree(root)
        os.replace(tmp, root)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # a failed export leaves nothing behind
    wall_s = time.perf_counter() - t0
    log.info(
        "wrote LeRobot dataset %s: %d episodes, %d frames from %d shards in %.1f s",
        root,
        episodes,
        frames,
        len(shards),
        wall_s,
    )
    return {
        "root": str(root),
        "episodes": episodes,
        "frames": frames,
        "shards": len(shards),
        "wall_s": wall_s,
    }


def _scalar(value) -> Any:
    """A (1,)-shaped feature cell as a Python scalar (stored as a plain value or a one-element list)."""
    return value[0] if isinstance(value, (list, tuple)) else value


def _task_names(suite: str) -> dict[str, str]:
    """instruction -> LIBERO task name of ``suite`` (to name the tasks of a dataset recorded elsewhere)."""
    from .sim import get_task, list_tasks

    return {get_task(suite, name).instruction: name for name in list_tasks(suite)}


def _decode_episode(ds, ep: int, key: str, timestamps: list[float]) -> list[np.ndarray]:
    """The uint8 HxWx3 frames of one episode of video feature ``key``, by LeRobot's own decoder."""
    from lerobot.datasets.video_utils import decode_video_frames

    start = ds.meta.episodes[ep][f"videos/{key}/from_timestamp"]
    frames = decode_video_frames(
        ds.root / ds.meta.get_video_file_path(ep, key),
        [start + t for t in timestamps],
        ds.tolerance_s,
        "pyav",
        return_uint8=True,
    )
    return [np.ascontiguousarray(f.permute(1, 2, 0).numpy()) for f in frames]


def import_lerobot(
    root: str | Path,
    shard_path: str,
    *,
    suite: str | None = None,
    success_key: str = "success",
    gamma: float | None = None,
    policy: str | None = None,
    overwrite: bool = False,
) -> list[Path]:
    """Write the episodes of the LeRobot dataset at ``root`` as rollout shards; returns their paths.

    ``shard_path`` is a template with ``{suite}``, ``{task}`` and ``{block}`` (the DAG's rollout layout, so
    the offline stages read the result in place). A dataset exported by :func:`export_lerobot` comes back
    shard for shard with its metadata (``gamma`` and ``policy`` are its own). One recorded elsewhere needs
    ``suite`` (its task strings name the suite's tasks by instruction), ``action`` and a per-frame outcome
    feature ``success_key`` (the episode succeeded if any frame says so, e.g. LeRobot's ``next.success``);
    ``gamma`` defaults to 0.99 (the default config's), ``policy`` to ``lerobot:<folder name>``; its
    cameras are its ``observation.images.<camera>`` videos, its initial states and seeds are unknown (-1),
    it has no simulator state (nor object state without ``observation.environment_state``), and it lands in
    block 0 of each task. Existing shards are refused before any frame is decoded unless ``overwrite``;
    the shards are written together or not at all.
    """
    LeRobotDataset = _require_lerobot()
    root = Path(root)
    if not is_lerobot_dataset(root):
        raise LeRobotFormatError(f"no LeRobot dataset at {root} (meta/info.json is missing)")
    side = json.loads((root / SIDECAR).read_text()) if (root / SIDECAR).exists() else None
    # A local root with its files never reaches the Hub; PyAV bundles its FFmpeg, while torchcodec (LeRobot's
    # default decoder) needs system FFmpeg libraries.
    ds = LeRobotDataset(f"local/{root.name}", root=root, video_backend="pyav")
    feats = ds.features
    ours = side is not None and all(name in feats for name in STRINGS.values())
    required = [success_key] + ([] if ours else ["action"])
    missing = [k for k in required if k not in feats]
    if missing:
        raise LeRobotFormatError(
            f"{root}: no feature {missing[0]!r} (features: {', '.join(sorted(feats))})"
            + (
                "; name the per-frame outcome label with success_key (--success-key)"
                if missing[0] == success_key
                else ""
            )
        )
    if ours and (gamma is not None or policy is not None):
        raise LeRobotFormatError(
            f"{root} was exported by vlaprobe: its gamma and policy are its shards' own (give neither)"
        )
    gamma = 0.99 if gamma is None else float(gamma)  # a foreign dataset's; an exported one keeps its shards'
    if not ours and suite is None:
        raise LeRobotFormatError(
            f"{root} was not exported by vlaprobe: name its LIBERO suite (suite=..., --suite)"
        )
    if not ours and ds.fps != FPS:
        log.warning(
            "%s records %d frames per second, LIBERO steps at %d: value_mc discounts per frame",
            root,
            ds.fps,
            FPS,
        )
    cams = (
        side["cameras"]
        if ours
        else [
            k[len("observation.images.") :] for k in ds.meta.video_keys if k.startswith("observation.images.")
        ]
    )
    if not cams:
        raise LeRobotFormatError(f"{root}: no video feature observation.images.<camera>")
    names = {} if ours else _task_names(suite)
    shard_meta = {tuple(s[k] for k in SHARD_KEY): s["metadata"] for s in side["shards"]} if ours else {}

    # Pass 1, the tabular columns only: every episode's rows, task and shard, before any video is decoded.
    hf = ds.hf_dataset.with_format(None)
    ep_col = np.asarray(hf["episode_index"])
    plan = []  # (episode, its rows as a column dict, its shard key)
    per_task: dict[tuple[str, str], int] = {}
    for ep in range(ds.meta.total_episodes):
        rows = np.flatnonzero(ep_col == ep)
        if len(rows) == 0:
            continue
        rec = hf.select(rows.tolist()).to_dict()
        order = np.argsort(rec["frame_index"], kind="stable")
        rec = {k: [v[i] for i in order] for k, v in rec.items()}
        if rec["frame_index"] != list(range(len(rows))):
            raise LeRobotFormatError(f"{root}: episode {ep}: frame_index is not 0..{len(rows) - 1}")
        instruction = ds.meta.tasks.iloc[int(rec["task_index"][0])].name
        if ours:
            key = (
                _scalar(rec[STRINGS["suite"]][0]),
                _scalar(rec[STRINGS["task"]][0]),
                int(_scalar(rec[SCALARS["block"][0]][0])),
            )
        elif instruction in names:
            key = (suite, names[instruction], 0)
        else:
            raise LeRobotFormatError(
                f"{root}: episode {ep}: task {instruction!r} is no instruction of suite {suite!r}"
            )
        plan.append((ep, rec, instruction, key))
    outs = {key: Path(shard_path.format(suite=key[0], task=key[1], block=key[2])) for *_, key in plan}
    existing = [str(p) for p in outs.values() if p.exists()]
    if existing and not overwrite:
        raise LeRobotFormatError(
            f"{existing[0]} exists ({len(existing)} rollout shard(s) would be replaced); "
            "replacing them needs overwrite (--force)"
        )

    # Pass 2: the rollout columns of each episode, its frames decoded by LeRobot's own video decoder.
    groups: dict[tuple[str, str, int], list[dict[str, list]]] = {}
    for ep, rec, instruction, key in plan:
        T = len(rec["frame_index"])
        success = bool(any(_scalar(v) for v in rec[success_key]))
        g = float(shard_meta.get(key, {}).get("vlaprobe.gamma", 0.99)) if ours else gamma
        cols: dict[str, list] = {k: v.tolist() for k, v in targets.episode_labels(T, success, g).items()}
        cols["instruction"] = [instruction] * T
        if ours:
            for col, name in STRINGS.items():
                cols[col] = [_scalar(v) for v in rec[name]]
            for col, (name, _) in SCALARS.items():
                cols[col] = [_scalar(v) for v in rec[name]]  # success and value_mc: stored, as exported
            for col, (name, _) in VECTORS.items():
                cols[col] = rec[name]
        else:
            index = per_task.get(key[:2], 0)
            per_task[key[:2]] = index + 1
            empty = [[] for _ in range(T)]
            cols |= {
                "episode_id": [episode_id(key[0], key[1], index)] * T,
                "suite": [key[0]] * T,
                "task": [key[1]] * T,
                "policy": [policy or f"lerobot:{root.name}"] * T,
                "init_index": [-1] * T,
                "episode_seed": [-1] * T,
                "action": rec["action"],
                "reward": [_scalar(v) for v in rec["next.reward"]]
                if "next.reward" in feats
                else [math.nan] * T,
                "proprio": rec.get("observation.state", empty),
                "sim_state": empty,
                "object_state": rec.get(VECTORS["object_state"][0], empty),
                "episode_index": [index] * T,
                "block": [0] * T,
                "step_s": [math.nan] * T,
                "render_s": [math.nan] * T,
            }
        stamps = [float(v) for v in rec["timestamp"]]
        for i, cam in enumerate(cams):
            pngs = [encode_png(f) for f in _decode_episode(ds, ep, IMAGE_FEATURE.format(camera=cam), stamps)]
            cols["image" if i == 0 else f"image_{cam}"] = pngs
        groups.setdefault(key, []).append(cols)

    tables = {}
    for key, parts in groups.items():
        meta = shard_meta.get(key) or {
            "vlaprobe.gamma": repr(gamma),
            "vlaprobe.cameras": json.dumps(cams),
            "vlaprobe.image_convention": f"as stored in {root} (assumed: {IMAGE_CONVENTION})",
        }
        schema = rollout_schema(tuple(cams[1:])).with_metadata(meta | {"vlaprobe.imported_from": str(root)})
        merged = {k: [v for p in parts for v in p[k]] for k in schema.names}
        table = pa.table(
            {k: pa.array(merged[k], type=schema.field(k).type) for k in schema.names}, schema=schema
        )
        try:
            check_rollout_table(table)
        except ContractError as exc:
            raise LeRobotFormatError(f"{root}: {'/'.join(map(str, key))}: {exc}") from None
        tables[key] = table
    with atomic_outputs({"/".join(map(str, key)): outs[key] for key in tables}) as tmp:
        for key, table in tables.items():
            parquet.write_table(table, tmp["/".join(map(str, key))])
    for key, table in tables.items():
        log.info(
            "imported %s: %d episodes, %d frames -> %s",
            "/".join(map(str, key)),
            len(groups[key]),
            table.num_rows,
            outs[key],
        )
    return [outs[key] for key in tables]
