"""Frozen features of vision-language(-action) models in transformers, from a local directory only: OpenVLA
and OpenVLA-OFT (kind ``openvla``: the checkpoint's own Prismatic modelling code, named by its
``config.json`` ``auto_map``) and native image-text-to-text models such as LLaVA (kind ``hf_vlm``).

Layers: ``vision`` (the vision backbone's patch features before the projector, mean-pooled), ``llm.N`` (the
LLM's residual stream after N layers, over the image tokens and the prompt; ``llm.0`` is the input
embedding) and ``llm_final`` (the LLM's normed output). ``pooling``: ``mean`` over attended tokens (default)
or ``last``, the last prompt token, from which OpenVLA decodes its first action token. The prompt is
OpenVLA's (``In: What action should the robot take to {instruction}?\\nOut:``) unless ``prompt`` says
otherwise; for ``openvla`` each prompt ends with the empty token 29871 that OpenVLA's ``predict_action``
appends. Images go through the checkpoint's processor as they are (OpenVLA's LIBERO checkpoints were
trained with a 90% center crop, which is not applied). OpenVLA's released code targets transformers 4.40
and needs timm 0.9.10-0.9.16 (in the ``vla`` extra); whether a checkpoint's code runs under this
environment's transformers is that checkpoint's matter, and a failure names it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa

from ..hub import ModelNotFoundError, load_pretrained, local_checkpoint
from .base import BackboneSpec, LayerNames, TorchEncoder, check_options, required_option

_LAYERS = LayerNames(("vision", "llm_final"), "llm")
OPENVLA_PROMPT = "In: What action should the robot take to {instruction}?\nOut:"
OPENVLA_ACTION_START = 29871  # the empty token OpenVLA's predict_action appends before decoding
# kind -> (default prompt, the checkpoint's own code via auto_map)
KINDS = {"openvla": (OPENVLA_PROMPT, True), "hf_vlm": ("<image>\n" + OPENVLA_PROMPT, False)}


class HFVLMFeatures(TorchEncoder):
    """Features of a transformers VLM/VLA over the policy camera image and the instruction."""

    columns = ("image", "instruction")

    def __init__(self, spec: BackboneSpec):
        check_options(
            spec, ("model", "layers", "pooling", "prompt", "dtype", "revision", "trust_remote_code")
        )
        self.spec = spec
        self.model_ref = required_option(spec, "model", "a local checkpoint directory")
        self.layers = _LAYERS.check(f"backbone {spec.name!r}", spec.options.get("layers", ("llm_final",)))
        self.pooling = spec.options.get("pooling", "mean")
        if self.pooling not in ("mean", "last"):
            raise ValueError(
                f"backbone {spec.name!r}: pooling must be 'mean' or 'last', got {self.pooling!r}"
            )
        default_prompt, self.remote_code = KINDS[spec.kind]
        if self.remote_code and spec.options.get("trust_remote_code") is not True:
            raise ValueError(
                f"backbone {spec.name!r} ({spec.kind}) runs the checkpoint's own Python code (its "
                f"config.json auto_map) with this process's rights: set `trust_remote_code: true` on "
                f"it once you trust where {self.model_ref!r} comes from"
            )
        self.prompt = str(spec.options.get("prompt", default_prompt))
        if "{instruction}" not in self.prompt:
            raise ValueError(
                f"backbone {spec.name!r}: prompt must contain '{{instruction}}', got {self.prompt!r}"
            )
        self.dtype = str(spec.options.get("dtype", "float32"))
        self._model = self._processor = None

    def _model_class(self, path: Path):
        """The checkpoint's own model class (OpenVLA: ``auto_map``), or transformers' image-text-to-text auto class."""
        if not self.remote_code:
            return "AutoModelForImageTextToText"
        auto_map = json.loads((path / "config.json").read_text()).get("auto_map", {})
        ref = auto_map.get("AutoModelForVision2Seq") or auto_map.get("AutoModelForImageTextToText")
        if not ref:
            raise ModelNotFoundError(
                f"backbone {self.spec.name!r}: {str(path)!r} has no OpenVLA modelling code "
                f"(config.json auto_map names no AutoModelForVision2Seq class)"
            )
        from transformers.dynamic_module_utils import get_class_from_dynamic_module

        return get_class_from_dynamic_module(ref, str(path), local_files_only=True)

    def check_layers_offline(self) -> None:
        conf = self.checkpoint_config(
            str(Path(self.model_ref).expanduser()), self.spec.options.get("revision")
        )
        depth = ((conf or {}).get("text_config") or {}).get("num_hidden_layers")  # OpenVLA's config has none
        if depth:
            _LAYERS.check_depth(
                f"backbone {self.spec.name!r}",
                self.layers,
                int(depth) - 1,
                f" (llm_final is the normed output after layer {int(depth) - 1})",
            )

    def load(self):
        if self._model is None:
            import torch
            from transformers import AutoProcessor

            who = f"backbone {self.spec.name!r}"
            path = Path(local_checkpoint(str(Path(self.model_ref).expanduser()), who))
            net = load_pretrained(
                self._model_class(path),
                str(path),
                who,
                self.spec.options.get("revision"),
                trust_remote_code=self.remote_code,
                dtype=getattr(torch, self.dtype),
            )
            self._processor = AutoProcessor.from_pretrained(
                str(path), local_files_only=True, trust_remote_code=self.remote_code
            )
            # Right padding: Prismatic inserts the patch tokens after column 0 and asserts BOS there.
            self._processor.tokenizer.padding_side = "right"
            depth = len(self._text_layers(net))
            _LAYERS.check_depth(
                who, self.layers, depth - 1, f" (llm_final is the normed output after layer {depth - 1})"
            )
            self._model = net.eval().to(self.device)
        return self._model

    @staticmethod
    def _text_layers(net):
        lm = getattr(net, "language_model", None) or net.model.language_model
        inner = getattr(lm, "model", lm)
        return inner.layers

    @staticmethod
    def _vision(net, pixel_values):
        """Patch features before the projector: Prismatic's fused ``vision_backbone`` or the model's vision tower."""
        backbone = getattr(net, "vision_backbone", None)
        if backbone is not None:
            return backbone(pixel_values)
        tower = getattr(net, "vision_tower", None) or net.model.vision_tower
        return tower(pixel_values=pixel_values).last_hidden_state

    @staticmethod
    def _with_action_start(inputs):
        """Append OpenVLA's empty token (29871) after each prompt, as its ``predict_action`` does before it
        decodes: the position ``pooling: last`` reads is the one the first action token comes from."""
        import torch

        ids, mask = inputs["input_ids"], inputs["attention_mask"]
        n = mask.sum(dim=1)
        new_ids = torch.cat([ids, torch.zeros_like(ids[:, :1])], dim=1)
        new_mask = torch.cat([mask, torch.zeros_like(mask[:, :1])], dim=1)
        for row, length in enumerate(n.tolist()):  # right padding: position `length` is the first pad
            if not (length and ids[row, length - 1] == OPENVLA_ACTION_START):
                new_ids[row, length], new_mask[row, length] = OPENVLA_ACTION_START, 1
        inputs["input_ids"], inputs["attention_mask"] = new_ids, new_mask
        return inputs

    def _pool(self, h, mask):
        if self.pooling == "last":  # the last attended position of each row
            idx = (mask * np.arange(mask.shape[1])[None]).argmax(axis=1)
            return h[np.arange(h.shape[0]), idx]
        w = mask[..., None].astype(np.float32)
        return (h * w).sum(axis=1) / w.sum(axis=1)

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        import torch
        from PIL import Image

        from ..storage.frames import decode_images

        net = self.load()
        images = [Image.fromarray(im) for im in decode_images(frames)]
        prompts = [
            self.prompt.format(instruction=str(t).lower().rstrip("."))
            for t in frames.column("instruction").to_pylist()
        ]
        inputs = self._processor(text=prompts, images=images, return_tensors="pt", padding=True)
        if self.spec.kind == "openvla":
            inputs = self._with_action_start(inputs)
        inputs = inputs.to(self.device)
        pixel_values = inputs["pixel_values"].to(getattr(torch, self.dtype))
        feats: dict[str, np.ndarray] = {}
        with torch.inference_mode():
            if "vision" in self.layers:
                feats["vision"] = self._vision(net, pixel_values).float().mean(dim=1).cpu().numpy()
            llm = [la for la in self.layers if la != "vision"]
            if llm:
                out = net(**{**inputs, "pixel_values": pixel_values}, output_hidden_states=True)
                mask = inputs["attention_mask"].cpu().numpy().astype(bool)
                hs = out.hidden_states
                extra = hs[0].shape[1] - mask.shape[1]
                if extra > 0:  # Prismatic inserts the patch tokens after BOS, outside the text mask
                    mask = np.concatenate(
                        [mask[:, :1], np.ones((mask.shape[0], extra), bool), mask[:, 1:]], axis=1
                    )
                for layer in llm:
                    h = hs[-1] if layer == "llm_final" else hs[_LAYERS.index(layer)]
                    feats[layer] = self._pool(h.float().cpu().numpy(), mask)
        return {k: v.astype(np.float32) for k, v in feats.items()}
