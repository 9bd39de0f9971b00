"""The learned imitation policy's own representation (``vlaprobe.learned``), read from its checkpoint.

Layers, bottom to top (the analogues of Pi0.5's vision / vlm.N / vlm_final): ``input`` (the standardised
input row: EfficientNet-Lite0 features of the agent view, proprioception, the instruction's MiniLM
embedding), ``trunk.N`` (the output of trunk layer N) and ``final`` (the normed last trunk layer, what the
action head reads). They do not depend on the action noise, so features are deterministic.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from .base import BackboneSpec, LayerNames, TorchEncoder, check_options, required_option

_LAYERS = LayerNames(("input", "final"), "trunk")


class LearnedPolicyFeatures(TorchEncoder):
    """Features of a trained learned policy over rollout frames (agent view, proprioception, instruction)."""

    columns = ("image", "proprio", "instruction")

    def __init__(self, spec: BackboneSpec):
        check_options(spec, ("checkpoint", "layers"))
        self.spec = spec
        self.checkpoint = required_option(
            spec, "checkpoint", "the trained policy file, e.g. the DAG's results/policies/learned/policy.pt"
        )
        self.layers = _LAYERS.check(f"backbone {spec.name!r}", spec.options.get("layers", ("final",)))
        self._model = self._encoder = None

    def check_depth(self, depth: int) -> None:
        """Refuse ``trunk.N`` beyond a model of ``depth`` trunk layers."""
        _LAYERS.check_depth(
            f"backbone {self.spec.name!r}",
            self.layers,
            depth - 1,
            f" (final is the normed output of trunk.{depth - 1})",
        )

    def check_layers_offline(self) -> None:
        """Where an external checkpoint exists, its depth bounds ``trunk.N`` (the DAG's own is checked against
        ``learned.model.depth`` instead: the DAG retrains it when that changes)."""
        from pathlib import Path

        from ..learned import read_checkpoint

        if Path(self.checkpoint).expanduser().is_file():
            self.check_depth(
                int(read_checkpoint(self.checkpoint, f"backbone {self.spec.name!r}")["config"]["depth"])
            )

    def load(self):
        if self._model is None:
            from ..learned import ObservationEncoder, load_model

            model = load_model(self.checkpoint, f"backbone {self.spec.name!r}")
            self.check_depth(model.cfg.depth)
            self._encoder = ObservationEncoder(model.cfg.image_layers, self.device)
            self._model = model
        return self._model

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        from ..storage.frames import decode_images

        model = self.load()
        images = np.stack(decode_images(frames))
        proprio = np.asarray(frames.column("proprio").to_pylist(), np.float32)
        rows = self._encoder.rows(
            self._encoder.image_features(images), proprio, frames.column("instruction").to_pylist()
        )
        return model.represent(rows, self.layers)
