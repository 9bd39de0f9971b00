"""Hugging Face vision encoders (DINOv2, CLIP vision, SigLIP vision) through transformers, from a model id
in the local Hugging Face cache or a local directory: nothing is ever downloaded.

Layers: ``hidden.N`` (the residual stream after transformer layer N; ``hidden.0`` is the patch embedding),
``last`` (the model's ``last_hidden_state``) and ``pooled`` (its ``pooler_output``). Token layers are pooled
by ``pooling``: ``cls`` (the first token; SigLIP has none, so it must use ``mean``) or ``mean`` over tokens.
Images are resized bilinearly to the model's ``image_size`` and normalised with the model's processor
statistics (``preprocessor_config.json`` when the directory has one, else the family's published values).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from ..hub import load_pretrained
from .base import BackboneSpec, LayerNames, TorchEncoder, check_options, required_option

_LAYERS = LayerNames(("last", "pooled"), "hidden")


# kind -> (transformers class, image mean, image std, has a CLS token)
FAMILIES: dict[str, tuple[str, tuple[float, ...], tuple[float, ...], bool]] = {
    "dinov2": ("Dinov2Model", (0.485, 0.456, 0.406), (0.229, 0.224, 0.225), True),
    "clip_vision": (
        "CLIPVisionModel",
        (0.48145466, 0.4578275, 0.40821073),
        (0.26862954, 0.26130258, 0.27577711),
        True,
    ),
    "siglip_vision": ("SiglipVisionModel", (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), False),
}


class HFVisionEncoder(TorchEncoder):
    """Frozen features of a transformers vision tower, pooled per chosen layer."""

    def __init__(self, spec: BackboneSpec):
        check_options(spec, ("model", "layers", "pooling", "image_size", "revision"))
        if spec.kind not in FAMILIES:
            raise ValueError(
                f"backbone {spec.name!r}: no HF vision family {spec.kind!r}; known: {sorted(FAMILIES)}"
            )
        self.model_ref = required_option(spec, "model", "a model id or a local directory")
        self.spec = spec
        self.cls_name, mean, std, self.has_cls = FAMILIES[spec.kind]
        self.layers = _LAYERS.check(f"backbone {spec.name!r}", spec.options.get("layers", ("last",)))
        self.pooling = spec.options.get("pooling", "cls" if self.has_cls else "mean")
        if self.pooling not in ("cls", "mean"):
            raise ValueError(f"backbone {spec.name!r}: pooling must be 'cls' or 'mean', got {self.pooling!r}")
        if self.pooling == "cls" and not self.has_cls:
            raise ValueError(f"backbone {spec.name!r}: {spec.kind} has no CLS token; use pooling: mean")
        self.mean, self.std = mean, std
        self._model = None
        self._size: int | None = spec.options.get("image_size")

    def check_layers_offline(self) -> None:
        conf = self.checkpoint_config(self.model_ref, self.spec.options.get("revision"))
        conf = (conf or {}).get(
            "vision_config", conf
        )  # a full CLIP/SigLIP checkpoint nests its tower's config
        if conf and "num_hidden_layers" in conf:
            _LAYERS.check_depth(f"backbone {self.spec.name!r}", self.layers, int(conf["num_hidden_layers"]))

    def load(self):
        if self._model is None:
            net = load_pretrained(
                self.cls_name,
                self.model_ref,
                f"backbone {self.spec.name!r}",
                self.spec.options.get("revision"),
            )
            cfg = net.config
            n = int(cfg.num_hidden_layers)
            _LAYERS.check_depth(f"backbone {self.spec.name!r}", self.layers, n)
            self._size = int(self._size or cfg.image_size)
            proc = Path(self.model_ref).expanduser() / "preprocessor_config.json"
            if proc.is_file():
                pp: dict[str, Any] = json.loads(proc.read_text())
                self.mean = tuple(pp.get("image_mean", self.mean))
                self.std = tuple(pp.get("image_std", self.std))
            self._model = net.eval().to(self.device)
        return self._model

    def _pool(self, h):
        return h[:, 0] if self.pooling == "cls" else h.mean(dim=1)

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        import torch

        net = self.load()
        with torch.inference_mode():
            x = self.image_batch(frames, self.mean, self.std, self._size)
            out = net(
                pixel_values=x, output_hidden_states=any(la.startswith("hidden.") for la in self.layers)
            )
            feats = {}
            for layer in self.layers:
                if layer == "pooled":
                    h = out.pooler_output
                elif layer == "last":
                    h = self._pool(out.last_hidden_state)
                else:
                    h = self._pool(out.hidden_states[_LAYERS.index(layer)])
                feats[layer] = h.float().cpu().numpy().astype(np.float32)
        return feats
