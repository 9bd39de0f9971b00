"""The paper's baseline feature families (Table 1) and a privileged oracle, computed from rollout columns.

``proprio`` (robot proprioception), ``random_projection`` (a fixed-seed Gaussian projection of the
pixels), ``progress`` (t/T), ``time_to_go`` ((T-t)/T), ``task_onehot``, and ``object_state`` (simulator
object poses: an oracle upper reference the paper does not have, labelled ``oracle``).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from .. import seeds
from ..rollouts import decode_png
from .base import BackboneSpec, check_options


def _list_column(frames: pa.Table, name: str) -> np.ndarray:
    col = frames.column(name).combine_chunks()
    width = len(col[0]) if len(col) else 0
    return np.asarray(col.flatten().to_numpy(zero_copy_only=False), dtype=np.float32).reshape(len(col), width)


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


class ObjectState(_Baseline):
    """Privileged object poses and articulated fixture joints: an oracle reference, not a policy feature."""

    columns = ("object_state",)
    oracle = True

    def _features(self, frames):
        return _list_column(frames, "object_state")


class Progress(_Baseline):
    """Elapsed fraction of the episode, t/T."""

    columns = ("progress",)

    def _features(self, frames):
        return frames.column("progress").to_numpy().astype(np.float32)[:, None]


class TimeToGo(_Baseline):
    """Remaining fraction of the episode, (T-t)/T."""

    columns = ("time_to_go",)

    def _features(self, frames):
        return frames.column("time_to_go").to_numpy().astype(np.float32)[:, None]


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
        self.dim = int(spec.options.get("dim", 512))
        self.seed = int(spec.options.get("seed", 0))
        if self.dim < 1:
            raise ValueError(f"backbone {spec.name!r}: dim must be >= 1, got {self.dim}")
        self._matrix: np.ndarray | None = None

    def matrix(self, n_pixels: int) -> np.ndarray:
        """The (n_pixels, dim) projection, drawn once per input size from (seed, n_pixels)."""
        if self._matrix is None or self._matrix.shape[0] != n_pixels:
            rng = seeds.generator(self.seed, seeds.name_key("random_projection"), n_pixels)
            self._matrix = (rng.standard_normal((n_pixels, self.dim), dtype=np.float32)
                            / np.float32(np.sqrt(self.dim)))
        return self._matrix

    def _features(self, frames):
        images = [decode_png(b) for b in frames.column("image").to_pylist()]
        x = np.stack(images).reshape(len(images), -1).astype(np.float32) / np.float32(255.0)
        return x @ self.matrix(x.shape[1])
