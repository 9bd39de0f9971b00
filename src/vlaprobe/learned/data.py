"""What the learned policy reads and learns from: its raw inputs for live observations or rollout frames, and
the demonstration chunks of successful rollout episodes."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..encoders import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    SentenceEncoder,
    efficientnet_features,
    image_tensor,
    load_efficientnet,
)
from .model import ACTION_DIM, Dims


class ObservationEncoder:
    """The policy's raw input rows: EfficientNet-Lite0 layers of the agent view (concatenated in
    ``image_layers`` order), the proprioception and the instruction's MiniLM embedding."""

    def __init__(self, image_layers: Sequence[str], device: str = "cpu", text_model: str | None = None):
        self.image_layers = tuple(image_layers)
        self.device = device
        self.text = SentenceEncoder(text_model, "learned policy", device)
        self._cnn = None

    def image_features(self, images: np.ndarray) -> np.ndarray:
        """(B, H, W, 3) uint8 agent-view images -> (B, D_image)."""
        if self._cnn is None:
            self._cnn = load_efficientnet(self.device)
        x = image_tensor(images, IMAGENET_MEAN, IMAGENET_STD, self.device)
        feats = efficientnet_features(self._cnn, x, self.image_layers)
        return np.concatenate([feats[layer] for layer in self.image_layers], axis=1)

    def rows(self, image_features: np.ndarray, proprio: np.ndarray, instructions: list[str]) -> np.ndarray:
        """Input rows from image features, proprioception and instruction texts."""
        return np.concatenate(
            [
                np.asarray(image_features, np.float32),
                np.asarray(proprio, np.float32),
                self.text.encode(list(instructions)),
            ],
            axis=1,
        ).astype(np.float32)

    def observation(self, obs: dict) -> np.ndarray:
        """The (1, D) input row of one live observation (its first camera is the agent view)."""
        if not obs["images"]:
            raise ValueError("learned policy: the observation has no image; render the agent view")
        image = next(iter(obs["images"].values()))
        return self.rows(
            self.image_features(image[None]), np.asarray(obs["proprio"])[None], [obs["instruction"]]
        )


@dataclass
class Demonstrations:
    """Training pairs: input rows and the H-step action chunk that followed each frame."""

    inputs: np.ndarray  # (N, D)
    chunks: np.ndarray  # (N, H, 7)
    dims: Dims
    episodes: list[str]  # episode_id of each distinct episode used, in order
    tasks: dict[str, int]  # episodes per task
    files: list[str]


def chunk_targets(actions: np.ndarray, horizon: int) -> np.ndarray:
    """(T, 7) executed actions -> (T, H, 7): the H actions from each step on, the last one repeated past the end."""
    idx = np.minimum(np.arange(len(actions))[:, None] + np.arange(horizon)[None, :], len(actions) - 1)
    return np.asarray(actions, np.float32)[idx]


def load_demonstrations(
    rollouts: Sequence[str],
    features: dict[str, Sequence[str]],
    horizon: int,
    encoder: ObservationEncoder,
    only_successful: bool = True,
) -> Demonstrations:
    """Successful episodes (all, unless ``only_successful``) of rollout shards as training pairs.
    ``features[layer]`` lists, per rollout shard (same order), its EfficientNet-Lite0 feature shard of that
    layer (the feature stage's contract)."""
    from ..storage.contracts import ContractError, check_feature_shard, check_rollout_table

    layers = encoder.image_layers
    for layer in layers:
        if len(features.get(layer, ())) != len(rollouts):
            raise ValueError(
                f"learned policy: need one {layer!r} feature shard per rollout shard "
                f"({len(rollouts)}), got {len(features.get(layer, ()))}"
            )
    inputs, chunks, episodes, tasks, seen = [], [], [], {}, set()
    for i, path in enumerate(rollouts):
        table = check_rollout_table(
            path,
            columns=(
                "episode_id",
                "task",
                "instruction",
                "t",
                "T",
                "success",
                "value_mc",
                "progress",
                "time_to_go",
                "action",
                "proprio",
            ),
        )
        df = table.to_pydict()
        feats = []
        for layer in layers:
            ft = check_feature_shard(features[layer][i], path, {"layer": layer})
            feats.append(np.stack(ft.column("feature").to_numpy(zero_copy_only=False)).astype(np.float32))
        image = np.concatenate(feats, axis=1)
        ids = np.asarray(df["episode_id"])
        seen |= set(df["task"])
        for ep in dict.fromkeys(df["episode_id"]):
            rows = np.flatnonzero(ids == ep)
            if only_successful and not df["success"][rows[0]]:
                continue
            actions = np.asarray([df["action"][r] for r in rows], np.float32)
            if actions.shape[1] != ACTION_DIM:
                raise ContractError(
                    f"{path}: episode {ep} has {actions.shape[1]}-d actions, expected {ACTION_DIM}"
                )
            proprio = np.asarray([df["proprio"][r] for r in rows], np.float32)
            inputs.append(encoder.rows(image[rows], proprio, [df["instruction"][r] for r in rows]))
            chunks.append(chunk_targets(actions, horizon))
            episodes.append(ep)
            tasks[df["task"][rows[0]]] = tasks.get(df["task"][rows[0]], 0) + 1
    if not inputs:
        raise ValueError(f"learned policy: no successful episode in {len(rollouts)} demonstration shard(s)")
    bare = sorted(seen - set(tasks))
    if bare:
        raise ValueError(
            f"learned policy: no successful demonstration of task(s) {bare}: it would roll out tasks "
            f"it never saw solved (more learned.demos episodes, or a lower temperature)"
        )
    x = np.concatenate(inputs)
    d_image = image.shape[1]
    dims = Dims(image=d_image, proprio=proprio.shape[1], text=x.shape[1] - d_image - proprio.shape[1])
    return Demonstrations(x, np.concatenate(chunks), dims, episodes, tasks, [str(p) for p in rollouts])
