"""The paper's baseline feature families (Table 1) and a privileged oracle, computed from rollout columns.

``proprio`` (robot proprioception), ``random_projection`` (a fixed-seed Gaussian projection of the
pixels), ``progress`` (t/T), ``time_to_go`` ((T-t)/T), ``task_onehot``, and ``object_state`` (privileged
simulator state: an oracle upper reference the paper does not have, labelled ``oracle``).
"""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa

from .. import seeds
from ..sim.libero_env import GOAL_ENTRIES, GOAL_PREFIX
from ..storage import arrow
from ..storage.frames import decode_images
from .base import BackboneSpec, check_options, int_option


def _list_column(frames: pa.Table, name: str) -> np.ndarray:
    col = frames.column(name).combine_chunks()
    width = len(col[0]) if len(col) else 0
    return np.asarray(arrow.to_numpy(col.flatten()), dtype=np.float32).reshape(len(col), width)


class _Baseline:
    layers = ("features",)
    oracle = False
    columns: tuple[str, ...] = ()

    def __init__(self, spec: BackboneSpec):
        check_options(spec, self.allowed_options())
        self.spec = spec

    def allowed_options(self) -> tuple[str, ...]:
        return ()

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        return {"features": self._features(frames)}


class Proprio(_Baseline):
    """Robot proprioception: eef position and axis-angle, gripper joints, arm joints (15-d)."""

    columns = ("proprio",)

    def _features(self, frames):
        return _list_column(frames, "proprio")


OBJECT_STATE_KEY = b"vlaprobe.object_state"  # the rollout shard's metadata: names of the object_state entries
JOINT_STEP = 0.01  # fixture joints rounded to 1 cm / 0.01 rad: a joint at rest is exactly constant


def object_state_layout(names: list[str]) -> tuple[list[str], list[int]]:
    """Movable objects (``obj/x`` ... ``obj/qw``, 7 entries each) and the indices of the fixture joints in an
    ``object_state`` vector, from its names (the rollout shard's metadata); the goal-role entries are neither."""
    objects = [n[:-2] for n in names if n.endswith("/x") and not n.startswith(GOAL_PREFIX)]
    pose = {f"{o}/{c}" for o in objects for c in ("x", "y", "z", "qx", "qy", "qz", "qw")}
    return objects, [i for i, n in enumerate(names) if n not in pose and not n.startswith(GOAL_PREFIX)]


class ObjectState(_Baseline):
    """Privileged scene state, an oracle reference and not a policy feature.

    Layer ``goal`` carries the task's goal in roles, so that every column means the same in every task: the
    carried object (the gripper where the goal is articulated) relative to the gripper and to its target,
    with both distances, the goal's articulated joint rounded to ``JOINT_STEP`` (0 where there is none) and
    the fingers. Layer ``relative`` carries the scene per object: every movable object relative to the
    gripper and to each other, the fingers and the fixture joints rounded; an object that only rests in the
    training tasks gives near-constant columns there. Layer ``raw`` is the whole ``object_state`` vector. The
    column names of ``goal`` and ``relative`` are in the feature shard's metadata."""

    columns = ("object_state", "proprio")
    layers = ("goal", "relative", "raw")
    oracle = True

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        meta = frames.schema.metadata or {}
        if OBJECT_STATE_KEY not in meta:
            raise ValueError(
                "object_state features need the rollout shard's object_state names "
                f"(metadata {OBJECT_STATE_KEY.decode()}); this frame table has none"
            )
        raw = _list_column(frames, "object_state")
        proprio = _list_column(frames, "proprio")
        objects, joints = object_state_layout(json.loads(meta[OBJECT_STATE_KEY]))
        pos = np.stack([raw[:, 7 * i : 7 * i + 3] for i in range(len(objects))], axis=1)  # (n, objects, 3)
        to_grip = pos - proprio[:, None, :3]
        pairs = [pos[:, i] - pos[:, j] for i in range(len(objects)) for j in range(i + 1, len(objects))]
        parts = [
            to_grip.reshape(len(raw), -1),
            np.linalg.norm(to_grip, axis=2),
            *pairs,
            proprio[:, 6:8],
            np.round(raw[:, joints] / JOINT_STEP) * JOINT_STEP,
        ]
        return {
            "goal": self._goal(raw, proprio, json.loads(meta[OBJECT_STATE_KEY])),
            "relative": np.concatenate(parts, axis=1).astype(np.float32),
            "raw": raw,
        }

    @staticmethod
    def _goal(raw: np.ndarray, proprio: np.ndarray, names: list[str]) -> np.ndarray:
        if not set(GOAL_ENTRIES) <= set(names):
            raise ValueError(
                "object_state layer 'goal' needs the goal-role entries (goal/carried, goal/target, "
                "goal/joint); this rollout shard predates them: rerun its rollouts"
            )
        at = {n: i for i, n in enumerate(names)}
        carried = raw[:, [at[f"{GOAL_PREFIX}carried/{c}"] for c in "xyz"]]
        target = raw[:, [at[f"{GOAL_PREFIX}target/{c}"] for c in "xyz"]]
        to_grip, to_target = carried - proprio[:, :3], target - carried
        joint = np.round(raw[:, at[f"{GOAL_PREFIX}joint"]] / JOINT_STEP) * JOINT_STEP
        return np.concatenate(
            [
                to_grip,
                np.linalg.norm(to_grip, axis=1, keepdims=True),
                to_target,
                np.linalg.norm(to_target, axis=1, keepdims=True),
                joint[:, None],
                proprio[:, 6:8],
            ],
            axis=1,
        ).astype(np.float32)

    @staticmethod
    def goal_names() -> list[str]:
        """Names of the ``goal`` layer's columns, in order."""
        return (
            [f"carried-gripper/{c}" for c in "xyz"]
            + ["|carried-gripper|"]
            + [f"target-carried/{c}" for c in "xyz"]
            + ["|target-carried|", "goal_joint (rounded)", "gripper/finger_left", "gripper/finger_right"]
        )

    @classmethod
    def layer_names(cls, layer: str, names: list[str]) -> list[str] | None:
        """The documented column names of ``layer`` (None for ``raw``: the rollout's object_state names)."""
        return {"goal": cls.goal_names, "relative": lambda: cls.relative_names(names)}.get(
            layer, lambda: None
        )()

    @staticmethod
    def relative_names(names: list[str]) -> list[str]:
        """Names of the ``relative`` layer's columns, in order."""
        objects, joints = object_state_layout(names)
        out = [f"{o}-gripper/{c}" for o in objects for c in "xyz"] + [f"|{o}-gripper|" for o in objects]
        out += [f"{a}-{b}/{c}" for i, a in enumerate(objects) for b in objects[i + 1 :] for c in "xyz"]
        return (
            out + ["gripper/finger_left", "gripper/finger_right"] + [f"{names[j]} (rounded)" for j in joints]
        )


class Progress(_Baseline):
    """Elapsed fraction of the episode, t/T."""

    columns = ("progress",)

    def _features(self, frames):
        return arrow.to_numpy(frames.column("progress")).astype(np.float32)[:, None]


class TimeToGo(_Baseline):
    """Remaining fraction of the episode, (T-t)/T."""

    columns = ("time_to_go",)

    def _features(self, frames):
        return arrow.to_numpy(frames.column("time_to_go")).astype(np.float32)[:, None]


class TaskOneHot(_Baseline):
    """One-hot task identity over the suite's tasks, in LIBERO's order."""

    columns = ("suite", "task")

    def _features(self, frames):
        from ..sim import list_tasks

        suites = frames.column("suite").to_pylist()
        tasks = frames.column("task").to_pylist()
        names = list_tasks(suites[0]) if suites else []
        out = np.zeros((len(tasks), len(names)), np.float32)
        for i, (suite, task) in enumerate(zip(suites, tasks)):
            if suite != suites[0]:
                raise ValueError("task_onehot expects one suite per feature shard")
            out[i, names.index(task)] = 1.0
        return out


class RandomProjection(_Baseline):
    """Pixels (scaled to [0, 1]) times a fixed-seed Gaussian matrix with N(0, 1/dim) entries."""

    columns = ("image",)

    def allowed_options(self):
        return ("dim", "seed")

    def __init__(self, spec: BackboneSpec):
        super().__init__(spec)
        # a projection is (pixels x dim) float32: 65,536 columns of a 128x128 frame are 12 GB already
        self.dim = int_option(spec, "dim", 512, 1, 65536)
        self.seed = int_option(spec, "seed", 0)
        self._matrix: np.ndarray | None = None

    def matrix(self, n_pixels: int) -> np.ndarray:
        """The (n_pixels, dim) projection, drawn once per input size from (seed, n_pixels)."""
        if self._matrix is None or self._matrix.shape[0] != n_pixels:
            rng = seeds.generator(self.seed, seeds.name_key("random_projection"), n_pixels)
            self._matrix = rng.standard_normal((n_pixels, self.dim), dtype=np.float32) / np.float32(
                np.sqrt(self.dim)
            )
        return self._matrix

    def _features(self, frames):
        images = decode_images(frames)
        x = np.stack(images).reshape(len(images), -1).astype(np.float32) / np.float32(255.0)
        return x @ self.matrix(x.shape[1])
