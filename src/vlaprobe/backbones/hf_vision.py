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
import re
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from .base import BackboneSpec, TorchEncoder, check_options

_LAYER = re.compile(r"^(last|pooled|hidden\.(\d+))$")


class ModelNotFoundError(FileNotFoundError):
    """A configured model id or directory that is not on this machine."""


# kind -> (transformers class, image mean, image std, has a CLS token)
FAMILIES: dict[str, tuple[str, tuple[float, ...], tuple[float, ...], bool]] = {
    "dinov2": ("Dinov2Model", (0.485, 0.456, 0.406), (0.229, 0.224, 0.225), True),
    "clip_vision": ("CLIPVisionModel", (0.48145466, 0.4578275, 0.40821073),
                    (0.26862954, 0.26130258, 0.27577711), True),
    "siglip_vision": ("SiglipVisionModel", (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), False),
}


def load_pretrained(cls_name, model: str, who: str, revision: str | None = None, **kwargs):
    """``cls.from_pretrained`` from a local directory or the local HF cache only; refuses partial weights.

    ``cls_name`` is a transformers class name or a class (e.g. one from a checkpoint's own code). A missing
    model raises :class:`ModelNotFoundError` naming the id and how to supply a local copy.
    """
    import transformers

    transformers.utils.logging.disable_progress_bar()
    cls = getattr(transformers, cls_name) if isinstance(cls_name, str) else cls_name
    cls_name = cls.__name__
    path = Path(model).expanduser()
    looks_local = path.is_absolute() or model.startswith(".") or path.exists()
    if looks_local and not path.is_dir():
        raise ModelNotFoundError(f"{who}: model directory {str(path)!r} does not exist")
    try:
        net, info = cls.from_pretrained(str(path) if looks_local else model, local_files_only=True,
                                        revision=revision, output_loading_info=True, **kwargs)
    except OSError as exc:
        raise ModelNotFoundError(
            f"{who}: model {model!r} is not on this machine and vlaprobe never downloads. Put a copy on disk "
            f"(on a machine with hub access: `hf download {model} --local-dir /path/to/{Path(model).name}`, or "
            f"`{cls_name}.from_pretrained(...).save_pretrained(dir)`) and set the backbone's `model:` to that local "
            f"directory, or fill the Hugging Face cache (HF_HOME) with it."
        ) from exc
    except RuntimeError as exc:  # e.g. tensor shapes of another architecture
        raise ModelNotFoundError(f"{who}: checkpoint {model!r} does not fit {cls_name}: refusing a partly "
                                 f"random model ({str(exc).splitlines()[0]})") from exc
    missing = sorted(info.get("missing_keys") or [])
    if missing:
        raise ModelNotFoundError(f"{who}: checkpoint {model!r} lacks {len(missing)} weight(s) of "
                                 f"{cls_name} (e.g. {missing[:3]}); refusing a partly random model")
    return net


class HFVisionEncoder(TorchEncoder):
    """Frozen features of a transformers vision tower, pooled per chosen layer."""

    def __init__(self, spec: BackboneSpec):
        check_options(spec, ("model", "layers", "pooling", "image_size", "revision"))
        if spec.kind not in FAMILIES:
            raise ValueError(f"backbone {spec.name!r}: no HF vision family {spec.kind!r}; known: {sorted(FAMILIES)}")
        if not spec.options.get("model"):
            raise ValueError(f"backbone {spec.name!r} ({spec.kind}): option `model` (a model id or a local "
                             f"directory) is required")
        self.spec = spec
        self.cls_name, mean, std, self.has_cls = FAMILIES[spec.kind]
        self.model_ref = str(spec.options["model"])
        self.layers = tuple(spec.options.get("layers", ("last",)))
        bad = [layer for layer in self.layers if not _LAYER.match(str(layer))]
        if bad or not self.layers:
            raise ValueError(f"backbone {spec.name!r}: layers must be 'last', 'pooled' or 'hidden.N', "
                             f"got {bad or 'none'}")
        self.pooling = spec.options.get("pooling", "cls" if self.has_cls else "mean")
        if self.pooling not in ("cls", "mean"):
            raise ValueError(f"backbone {spec.name!r}: pooling must be 'cls' or 'mean', got {self.pooling!r}")
        if self.pooling == "cls" and not self.has_cls:
            raise ValueError(f"backbone {spec.name!r}: {spec.kind} has no CLS token; use pooling: mean")
        self.mean, self.std = mean, std
        self._model = None
        self._size: int | None = spec.options.get("image_size")

    def load(self):
        if self._model is None:
            net = load_pretrained(self.cls_name, self.model_ref, f"backbone {self.spec.name!r}",
                                  self.spec.options.get("revision"))
            cfg = net.config
            n = int(cfg.num_hidden_layers)
            for layer in self.layers:
                m = _LAYER.match(layer)
                if m.group(2) is not None and not 0 <= int(m.group(2)) <= n:
                    raise ValueError(f"backbone {self.spec.name!r}: {layer} out of range: hidden.0..hidden.{n}")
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
            out = net(pixel_values=x, output_hidden_states=any(la.startswith("hidden.") for la in self.layers))
            feats = {}
            for layer in self.layers:
                if layer == "pooled":
                    h = out.pooler_output
                elif layer == "last":
                    h = self._pool(out.last_hidden_state)
                else:
                    h = self._pool(out.hidden_states[int(layer.split(".")[1])])
                feats[layer] = h.float().cpu().numpy().astype(np.float32)
        return feats
