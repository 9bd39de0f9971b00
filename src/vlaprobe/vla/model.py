"""A loaded LeRobot VLA: preprocessed batches from LIBERO observations, chunks for explicit noise, features.

Observations follow the env's conventions, which are LeRobot's for LIBERO: images already rotated 180
degrees, the 8-d state (eef position, axis-angle, two gripper joints). Each of the checkpoint's image
features is fed the env camera its name stands for (``CAMERA_OF_KEY``: LeRobot's LIBERO names and openpi's),
whatever the order of either list; ``cameras`` must be exactly the cameras the checkpoint reads, so no image
feature is silently padded as an empty image and no camera is silently dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .adapters import adapter
from .base import VLAAdapter
from .configuration import STATE_DIM, VLAConfig

# The env camera behind each image key that LIBERO checkpoints use (LeRobot's LIBERO datasets, openpi's).
CAMERA_OF_KEY: dict[str, str] = {
    "observation.images.image": "agentview",
    "observation.images.agentview": "agentview",
    "observation.images.agentview_image": "agentview",
    "observation.images.base_0_rgb": "agentview",
    "observation.images.image2": "robot0_eye_in_hand",
    "observation.images.wrist_image": "robot0_eye_in_hand",
    "observation.images.wrist": "robot0_eye_in_hand",
    "observation.images.eye_in_hand_image": "robot0_eye_in_hand",
    "observation.images.left_wrist_0_rgb": "robot0_eye_in_hand",
}


def camera_map(kind: str, image_keys, cameras) -> dict[str, str]:
    """Image feature -> env camera, by name; refuses a key no LIBERO camera has and a camera list that is not
    exactly the checkpoint's cameras."""
    unknown = [k for k in image_keys if k not in CAMERA_OF_KEY]
    if unknown:
        table = ", ".join(f"{k} -> {c}" for k, c in CAMERA_OF_KEY.items())
        raise ValueError(
            f"{kind}: image feature {unknown[0]!r} names no known LIBERO camera (known: {table})"
        )
    need = {k: CAMERA_OF_KEY[k] for k in image_keys}
    missing = sorted(set(need.values()) - set(cameras))
    extra = sorted(set(cameras) - set(need.values()))
    problems = ([f"missing {missing}"] if missing else []) + ([f"not read by it: {extra}"] if extra else [])
    if problems:
        raise ValueError(
            f"{kind}: the checkpoint reads cameras {sorted(set(need.values()))} (image features "
            f"{list(need)}), the config gives {list(cameras)}: {'; '.join(problems)} (set `cameras` "
            f"and render them: sim.cameras)"
        )
    return need


@dataclass
class LoadedVLA:
    """A LeRobot policy with its processors: batches from LIBERO observations, seeded chunks, prefix features."""

    cfg: VLAConfig
    policy: Any
    pre: Any
    post: Any
    image_keys: tuple[str, ...] = field(init=False)
    camera_of: dict[str, str] = field(init=False)

    def __post_init__(self) -> None:
        self.image_keys = tuple(self.policy.config.image_features)
        self.camera_of = camera_map(self.cfg.kind, self.image_keys, self.cfg.cameras)

    @property
    def kind(self) -> VLAAdapter:
        return adapter(self.cfg.kind)

    @property
    def chunk_size(self) -> int:
        return int(self.policy.config.chunk_size)

    @property
    def noise_shape(self) -> tuple[int, int]:
        """The flow-matching noise of one chunk: (chunk_size, max_action_dim)."""
        return self.chunk_size, int(self.policy.config.max_action_dim)

    def noise(self, rng: np.random.Generator, temperature: float = 1.0) -> np.ndarray:
        """One chunk's flow-matching noise, every draw from ``rng`` (normal with sd ``temperature``, float32)."""
        return rng.standard_normal(self.noise_shape, dtype=np.float32) * np.float32(temperature)

    def raw_batch(
        self, images: list[dict[str, np.ndarray]], states: np.ndarray, instructions: list[str]
    ) -> dict:
        """B observations keyed as the checkpoint's features, before its processors: each image feature gets
        its camera's HxWx3 uint8 images as (B, 3, H, W) floats in [0, 1], the 8-d state, the texts."""
        import torch

        raw: dict[str, Any] = {}
        for key in self.image_keys:
            arr = np.stack([im[self.camera_of[key]] for im in images])
            raw[key] = torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2))).float().div_(255.0)
        raw["observation.state"] = torch.from_numpy(np.asarray(states, np.float32)[:, :STATE_DIM].copy())
        raw["task"] = list(instructions)
        return raw

    def batch(self, images: list[dict[str, np.ndarray]], states: np.ndarray, instructions: list[str]) -> dict:
        """The preprocessed batch of B observations (``raw_batch`` through the checkpoint's pre-processor)."""
        return self.pre(self.raw_batch(images, states, instructions))

    def sample(self, batch: dict, noise: np.ndarray) -> np.ndarray:
        """Action chunks (B, chunk_size, action_dim) in env units for explicit noise (B, chunk, max_dim)."""
        import torch

        device = next(self.policy.parameters()).device
        with torch.inference_mode():
            actions = self.policy.predict_action_chunk(batch, noise=torch.as_tensor(noise, device=device))
            actions = self.post(actions)
        return actions.float().cpu().numpy()

    def vlm_depth(self) -> int:
        return len(self.kind.text_model(self.policy.model).layers)

    def features(self, batch: dict, layers: tuple[str, ...]) -> dict[str, np.ndarray]:
        """Pooled features per layer (see ``backbones.lerobot_vla``); the prefix pass ignores the action noise.

        VLM layers are read with forward hooks during the policy's own prefix pass: ``vlm.N`` is the input of
        layer N's first norm (the residual stream after N layers), ``vlm_final`` the final norm's output.
        """
        import torch

        model, kind = self.policy.model, self.kind
        out: dict[str, np.ndarray] = {}
        with torch.inference_mode():
            images, img_masks = kind.images(self.policy, batch)
            if (
                "vision" in layers
            ):  # the tower's patch tokens before the projector, mean-pooled, cameras concatenated
                tower = kind.vision_tower(model)
                dtype = next(tower.parameters()).dtype
                pooled = [
                    tower(pixel_values=img.to(dtype)).last_hidden_state.float().mean(dim=1)
                    for img in images[: len(self.image_keys)]
                ]
                out["vision"] = torch.cat(pooled, dim=1).cpu().numpy()
            vlm = [la for la in layers if la != "vision"]
            if vlm:
                text = kind.text_model(model)
                seen: dict[str, Any] = {}

                def keep(layer: str, use_input: bool):
                    def hook(module, inputs, output):
                        value = (
                            inputs[0] if use_input else (output[0] if isinstance(output, tuple) else output)
                        )
                        seen.setdefault(layer, value.detach())

                    return hook

                hooks = [
                    (
                        text.norm if la == "vlm_final" else text.layers[int(la.split(".")[1])].input_layernorm
                    ).register_forward_hook(keep(la, la != "vlm_final"))
                    for la in vlm
                ]
                try:
                    pad = kind.prefix_pass(self.policy, batch, images, img_masks)
                finally:
                    for h in hooks:
                        h.remove()
                w = pad.unsqueeze(-1).to(
                    torch.float32
                )  # mean over valid prefix tokens (no padding, no empty camera)
                for layer in vlm:
                    out[layer] = ((seen[layer].float() * w).sum(dim=1) / w.sum(dim=1)).cpu().numpy()
        return {k: v.astype(np.float32) for k, v in out.items()}
