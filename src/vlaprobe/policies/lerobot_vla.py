"""Pi0.5 and SmolVLA through LeRobot 0.6.1, the ``vla`` extra: one loaded model serves as an online policy
(:class:`VLAPolicy`) and as a feature extractor (``backbones.lerobot_vla``).

Loading goes through LeRobot's own ``from_pretrained`` and its saved pre/post-processor pipelines (LIBERO
image keys, the tokenizer, quantile normalisation), from a local directory or the local Hugging Face cache
only. LeRobot's Pi0.5 loader returns a randomly initialised model when its weights fail to load, printing
a message only, and its generic loader (SmolVLA) loads non-strictly: :func:`load_vla` loads strictly, detects
both and refuses, unless ``allow_random_weights`` is set (tests). SmolVLA also builds its VLM from
``vlm_model_name`` (config and processor files): option ``vlm`` points it at a local SmolVLM directory.

Observations follow the env's conventions, which are LeRobot's for LIBERO: images already rotated 180
degrees, the 8-d state (eef position, axis-angle, two gripper joints). ``cameras`` lists the env cameras in
the order of the policy's image features; image features with no camera are left out of the batch, and
the policy pads them as masked empty images (LeRobot's behaviour).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import seeds
from .base import EpisodeContext

log = logging.getLogger(__name__)

@dataclass(frozen=True)
class VLAKind:
    """Where one LeRobot VLA keeps the parts vlaprobe reads: its policy class, its image preprocessing, its
    vision tower, its VLM text stack (``layers``, ``norm``) and the prefix pass that fills the VLM's cache."""

    module: str
    policy_class: str

    def images(self, policy, batch):
        if self.policy_class == "PI05Policy":
            return policy._preprocess_images(batch)
        return policy.prepare_images(batch)

    def vision_tower(self, model):
        if self.policy_class == "PI05Policy":
            return model.paligemma_with_expert.paligemma.model.vision_tower
        return model.vlm_with_expert.get_vlm_model().vision_model

    def text_model(self, model):
        if self.policy_class == "PI05Policy":
            return model.paligemma_with_expert.paligemma.model.language_model
        return model.vlm_with_expert.get_vlm_model().text_model

    def prefix_pass(self, policy, batch, images, img_masks):
        """Run the VLM over the prefix exactly as the policy's ``sample_actions`` does; returns its pad mask."""
        import torch

        tokens, masks = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
        model = policy.model
        if self.policy_class == "PI05Policy":
            from lerobot.policies.pi05 import modeling_pi05 as m

            embs, pad, att = model.embed_prefix(images, img_masks, tokens, masks)
            self.text_model(model).config._attn_implementation = "eager"  # as LeRobot's prefix pass sets it
            model.paligemma_with_expert.forward(
                attention_mask=m.prepare_attention_masks_4d(m.make_att_2d_masks(pad, att)),
                position_ids=torch.cumsum(pad, dim=1) - 1, past_key_values=None, inputs_embeds=[embs, None],
                use_cache=True)
        else:
            from lerobot.policies.smolvla import modeling_smolvla as m

            embs, pad, att = model.embed_prefix(images, img_masks, tokens, masks, state=policy.prepare_state(batch))
            model.vlm_with_expert.forward(attention_mask=m.make_att_2d_masks(pad, att),
                                          position_ids=torch.cumsum(pad, dim=1) - 1, past_key_values=None,
                                          inputs_embeds=[embs, None], use_cache=True)
        return pad


VLA_KINDS: dict[str, VLAKind] = {
    "pi05": VLAKind("lerobot.policies.pi05", "PI05Policy"),
    "smolvla": VLAKind("lerobot.policies.smolvla", "SmolVLAPolicy"),
}
STATE_DIM = 8  # the LIBERO state of openpi/LeRobot, the first 8 entries of the rollouts' proprio
# Lines LeRobot's Pi0.5 loader prints when it keeps (part of) a random initialisation.
_RANDOM_WEIGHT_MARKERS = ("Returning model without loading pretrained weights", "Could not load state dict",
                          "Missing keys when loading state dict")


class VLAUnavailableError(ImportError):
    """The ``vla`` extra (LeRobot 0.6.1, Python >= 3.12) is not installed."""


class RandomWeightsError(RuntimeError):
    """A checkpoint whose weights did not load: the model would run randomly initialised."""


def require_lerobot():
    """Import LeRobot or say how to install it."""
    try:
        import lerobot
    except ImportError as exc:
        raise VLAUnavailableError(
            "Pi0.5/SmolVLA need LeRobot 0.6.1: install vlaprobe's `vla` extra into a Python >= 3.12 environment "
            "(`pip install -e '.[vla]'`, about 3 GB with torch; README, 'VLA backbones')") from exc
    return lerobot


@dataclass(frozen=True)
class VLAConfig:
    """Which LeRobot VLA to load and how: a hashable key of the per-process model cache."""

    kind: str
    model: str
    device: str = "cpu"
    cameras: tuple[str, ...] = ("agentview",)
    tokenizer: str | None = None          # a local tokenizer directory replacing the checkpoint's
    vlm: str | None = None                # SmolVLA: a local SmolVLM directory replacing ``vlm_model_name``
    temperature: float = 1.0              # scale of the sampled candidates' noise (greedy keeps 1: the standard decode)
    num_inference_steps: int | None = None
    revision: str | None = None
    allow_random_weights: bool = False    # tests only: accept a checkpoint whose weights did not load

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if self.kind not in VLA_KINDS:
            raise ValueError(f"unknown VLA kind {self.kind!r}; known: {', '.join(VLA_KINDS)}")
        if not self.model:
            raise ValueError(f"{self.kind}: option `model` (a local checkpoint directory or a model id in the "
                             f"local Hugging Face cache) is required")
        if not self.cameras:
            raise ValueError(f"{self.kind}: `cameras` must name at least one env camera")
        if not self.temperature > 0:
            raise ValueError(f"{self.kind}: temperature must be > 0, got {self.temperature}")


def _resolve(cfg: VLAConfig) -> str:
    """The checkpoint's local directory (``hub.local_checkpoint``): LeRobot's Pi0.5 ``from_pretrained`` ignores
    ``local_files_only`` for its weights, so everything downstream reads this directory instead."""
    from ..hub import local_checkpoint

    return local_checkpoint(cfg.model, cfg.kind, cfg.revision, " (its tokenizer too: option `tokenizer:`)",
                            what="LeRobot checkpoint")


def _check_loaded(policy, path: str, printed: str, cfg: VLAConfig, error: Exception | None = None) -> None:
    """Refuse a model that LeRobot left (partly) randomly initialised."""
    problems = [m for m in _RANDOM_WEIGHT_MARKERS if m in printed]
    if error is not None:
        problems.append(f"{type(error).__name__}: {str(error).splitlines()[0][:300]}")
    if not problems:
        from safetensors import safe_open
        from transformers.utils import cached_file

        weights = cached_file(path, "model.safetensors", local_files_only=True)
        state = policy.state_dict()
        with safe_open(weights, "pt") as f:  # spot-check: a tensor of the file is the model's
            keys = [k for k in f.keys() if k in state or f"model.{k}" in state]
            if not keys:
                problems.append("no tensor name of the checkpoint is the model's")
            else:
                key = keys[len(keys) // 2]
                name = key if key in state else f"model.{key}"
                if not bool((f.get_tensor(key).to(state[name].dtype) == state[name].cpu()).all()):
                    problems.append(f"tensor {key} differs from the checkpoint")
    if problems and not cfg.allow_random_weights:
        raise RandomWeightsError(f"{cfg.kind}: the weights of {cfg.model!r} did not load ({'; '.join(problems)}); "
                                 f"refusing a randomly initialised model. LeRobot said:\n{printed.strip()}")
    if problems:
        log.warning("%s: running with random weights (allow_random_weights): %s", cfg.kind, problems)


@functools.lru_cache(maxsize=2)
def load_vla(cfg: VLAConfig) -> "LoadedVLA":
    """Load (once per process and config) a LeRobot VLA with its pre/post-processors."""
    require_lerobot()
    import importlib

    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    import torch

    path = _resolve(cfg)
    kind = VLA_KINDS[cfg.kind]
    cls = getattr(importlib.import_module(kind.module), kind.policy_class)
    config = PreTrainedConfig.from_pretrained(path, local_files_only=True)
    config.device = cfg.device
    if cfg.num_inference_steps:  # Pi0.5 calls them num_inference_steps, SmolVLA num_steps
        setattr(config, "num_inference_steps" if hasattr(config, "num_inference_steps") else "num_steps",
                int(cfg.num_inference_steps))
    if cfg.vlm:
        config.vlm_model_name = str(Path(cfg.vlm).expanduser())
    if hasattr(config, "load_vlm_weights"):  # SmolVLA: the VLM's weights are in the checkpoint, not fetched
        config.load_vlm_weights = False
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            policy = cls.from_pretrained(path, config=config, local_files_only=True, strict=True)
    except torch.cuda.OutOfMemoryError:
        raise
    except (OSError, RuntimeError, ValueError, KeyError) as exc:  # strict loading: a missing weights file,
        # missing or mismatched tensors
        _check_loaded(None, path, printed.getvalue(), cfg, exc)  # raises unless random weights are allowed
        with contextlib.redirect_stdout(io.StringIO()):
            policy = cls(config).to(cfg.device)
    else:
        _check_loaded(policy, path, printed.getvalue(), cfg)
    overrides: dict[str, Any] = {"device_processor": {"device": cfg.device}}
    tokenizer = cfg.tokenizer or cfg.vlm
    if tokenizer:
        overrides["tokenizer_processor"] = {"tokenizer_name": str(Path(tokenizer).expanduser())}
    pre, post = make_pre_post_processors(policy.config, pretrained_path=path, preprocessor_overrides=overrides)
    return LoadedVLA(cfg, policy.eval(), pre, post)


@dataclass
class LoadedVLA:
    """A LeRobot policy with its processors: batches from LIBERO observations, seeded chunks, prefix features."""

    cfg: VLAConfig
    policy: Any
    pre: Any
    post: Any
    image_keys: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        keys = tuple(self.policy.config.image_features)
        if len(self.cfg.cameras) > len(keys):
            raise ValueError(f"{self.cfg.kind}: {len(self.cfg.cameras)} cameras {list(self.cfg.cameras)} for "
                             f"{len(keys)} image features {list(keys)}")
        self.image_keys = keys[: len(self.cfg.cameras)]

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

    def batch(self, images: list[dict[str, np.ndarray]], states: np.ndarray, instructions: list[str]) -> dict:
        """The preprocessed batch of B observations: per-camera HxWx3 uint8 images, (B, >=8) states, texts."""
        import torch

        raw: dict[str, Any] = {}
        for key, cam in zip(self.image_keys, self.cfg.cameras):
            arr = np.stack([im[cam] for im in images])
            raw[key] = torch.from_numpy(np.ascontiguousarray(arr.transpose(0, 3, 1, 2))).float().div_(255.0)
        raw["observation.state"] = torch.from_numpy(np.asarray(states, np.float32)[:, :STATE_DIM].copy())
        raw["task"] = list(instructions)
        return self.pre(raw)

    def sample(self, batch: dict, noise: np.ndarray) -> np.ndarray:
        """Action chunks (B, chunk_size, action_dim) in env units for explicit noise (B, chunk, max_dim)."""
        import torch

        device = next(self.policy.parameters()).device
        with torch.inference_mode():
            actions = self.policy.predict_action_chunk(batch, noise=torch.as_tensor(noise, device=device))
            actions = self.post(actions)
        return actions.float().cpu().numpy()

    @property
    def kind(self) -> VLAKind:
        return VLA_KINDS[self.cfg.kind]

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
            if "vision" in layers:  # the tower's patch tokens before the projector, mean-pooled, cameras concatenated
                tower = kind.vision_tower(model)
                dtype = next(tower.parameters()).dtype
                pooled = [tower(pixel_values=img.to(dtype)).last_hidden_state.float().mean(dim=1)
                          for img in images[: len(self.image_keys)]]
                out["vision"] = torch.cat(pooled, dim=1).cpu().numpy()
            vlm = [la for la in layers if la != "vision"]
            if vlm:
                text = kind.text_model(model)
                seen: dict[str, Any] = {}

                def keep(layer: str, use_input: bool):
                    def hook(module, inputs, output):
                        value = inputs[0] if use_input else (output[0] if isinstance(output, tuple) else output)
                        seen.setdefault(layer, value.detach())
                    return hook

                hooks = [(text.norm if la == "vlm_final" else text.layers[int(la.split(".")[1])].input_layernorm)
                         .register_forward_hook(keep(la, la != "vlm_final")) for la in vlm]
                try:
                    pad = kind.prefix_pass(self.policy, batch, images, img_masks)
                finally:
                    for h in hooks:
                        h.remove()
                w = pad.unsqueeze(-1).to(torch.float32)  # mean over valid prefix tokens (no padding, no empty camera)
                for layer in vlm:
                    out[layer] = ((seen[layer].float() * w).sum(dim=1) / w.sum(dim=1)).cpu().numpy()
        return {k: v.astype(np.float32) for k, v in out.items()}


class VLAPolicy:
    """A LeRobot VLA behind the Policy protocol.

    ``sample_chunk`` draws the flow-matching noise from the generator it is given and passes it explicitly;
    ``sample_chunks`` does K candidates in one batched call. ``greedy_chunk`` is the policy's standard
    decode (noise from a standard normal), with the noise from the episode seed and the step, so a rerun
    reproduces it.
    """

    def __init__(self, task: str, cfg: VLAConfig):
        self.task, self.cfg = task, cfg
        self.name = cfg.kind
        self._vla: LoadedVLA | None = None
        self._episode: EpisodeContext | None = None

    @property
    def vla(self) -> LoadedVLA:
        if self._vla is None:  # temperature only scales sampling noise: the model is shared across it
            self._vla = load_vla(dataclasses.replace(self.cfg, temperature=1.0))
        return self._vla

    @property
    def chunk_size(self) -> int:
        return self.vla.chunk_size

    def reset(self, episode: EpisodeContext) -> None:
        self._episode = episode

    def _batch(self, obs: dict[str, Any], n: int) -> dict:
        missing = [c for c in self.cfg.cameras if c not in obs["images"]]
        if missing:
            raise ValueError(f"{self.name}: the observation has no image from camera(s) {missing}; render them "
                             f"(rollouts/online `cameras`)")
        return self.vla.batch([obs["images"]] * n, np.repeat(np.asarray(obs["state"])[None], n, axis=0),
                              [obs["instruction"]] * n)

    def sample_chunks(self, obs: dict[str, Any], rngs: list[np.random.Generator],
                      temperature: float | None = None) -> np.ndarray:
        """K chunks (K, chunk_size, 7) in one batched call, candidate k's noise drawn from ``rngs[k]``."""
        temp = self.cfg.temperature if temperature is None else temperature
        noise = np.stack([self.vla.noise(rng, temp) for rng in rngs])
        return self.vla.sample(self._batch(obs, len(rngs)), noise)

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return self.sample_chunks(obs, [rng])[0]

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        seed = 0 if self._episode is None else self._episode.episode_seed
        rng = seeds.generator(seed, seeds.STREAM_GREEDY_NOISE, int(obs["t"]))
        return self.sample_chunks(obs, [rng], temperature=1.0)[0]
