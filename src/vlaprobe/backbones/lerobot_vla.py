"""Frozen features of a LeRobot VLA (Pi0.5, SmolVLA) through its own model and pre-processing (the ``vla`` extra).

Layers: ``vision`` (the vision tower's patch tokens before the projector, mean-pooled, one block per
camera, concatenated in the policy's camera order), ``vlm.N`` (the residual stream after N VLM layers, i.e.
the input of layer N, in the policy's own prefix pass; ``vlm.0`` is the input embedding) and ``vlm_final``
(the VLM's normed final output, the paper's ``vlm_final_output``). The prefix is what the policy's action
expert attends to: images, the instruction (Pi0.5: with the discretised state), SmolVLA's state token. VLM
layers are pooled as the mean over its valid tokens (no padding, no empty camera). The prefix pass does not
depend on the action noise, so features are deterministic.

Frames supply the cameras: the rollouts' first camera is the ``image`` column and must be the policy's
first camera (``cameras[0]``); later cameras come from ``image_<camera>`` columns. The state is the first 8
entries of ``proprio``.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from .base import BackboneSpec, LayerNames, TorchEncoder, check_options

_LAYERS = LayerNames(("vision", "vlm_final"), "vlm")


class VLAFeatures(TorchEncoder):
    """Features of a LeRobot VLA; the model is shared with the online policy of the same config."""

    def __init__(self, spec: BackboneSpec):
        from ..vla import VLAConfig

        check_options(
            spec, ("model", "layers", "cameras", "tokenizer", "vlm", "revision", "allow_random_weights")
        )
        self.spec = spec
        self.layers = _LAYERS.check(f"backbone {spec.name!r}", spec.options.get("layers", ("vlm_final",)))
        self.cfg = VLAConfig(
            kind=spec.kind,
            model=str(spec.options.get("model") or ""),
            device=self.device,
            cameras=tuple(spec.options.get("cameras", ("agentview",))),
            tokenizer=spec.options.get("tokenizer"),
            vlm=spec.options.get("vlm"),
            revision=spec.options.get("revision"),
            allow_random_weights=bool(spec.options.get("allow_random_weights", False)),
        )
        self.columns = ("image", "proprio", "instruction", *(f"image_{c}" for c in self.cfg.cameras[1:]))
        self._vla = None

    def _check_depth(self, depth: int) -> None:
        _LAYERS.check_depth(
            f"backbone {self.spec.name!r}",
            self.layers,
            depth - 1,
            f" (vlm_final is the normed output after layer {depth - 1})",
        )

    def check_layers_offline(self) -> None:
        from ..vla import adapter

        conf = self.checkpoint_config(self.cfg.model, self.cfg.revision)
        depth = adapter(self.spec.kind).config_depth(conf, self.cfg.vlm) if conf else None
        if depth:
            self._check_depth(depth)

    def load(self):
        if self._vla is None:
            from ..vla import load_vla

            vla = load_vla(self.cfg)
            self._check_depth(vla.vlm_depth())
            self._vla = vla
        return self._vla

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        from ..storage.frames import decode_images

        vla = self.load()
        cols = {cam: ("image" if i == 0 else f"image_{cam}") for i, cam in enumerate(self.cfg.cameras)}
        decoded = {cam: decode_images(frames, col) for cam, col in cols.items()}
        images = [{cam: decoded[cam][i] for cam in cols} for i in range(frames.num_rows)]
        states = np.asarray(frames.column("proprio").to_pylist(), np.float32)
        batch = vla.batch(images, states, frames.column("instruction").to_pylist())
        return vla.features(batch, self.layers)
