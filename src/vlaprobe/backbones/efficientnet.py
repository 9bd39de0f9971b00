"""EfficientNet-Lite0 (ImageNet-pretrained, Apache-2.0 weights shipped as a PyPI package): a real frozen
vision encoder that runs offline on the CPU. Layers: ``blocks.N`` (output of MBConv block N) and ``head``
(the final 1280-channel convolution), each mean-pooled over space.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from ..encoders import (
    EFFICIENTNET_BLOCKS,
    IMAGENET_MEAN,
    IMAGENET_STD,
    efficientnet_features,
    load_efficientnet,
)
from .base import BackboneSpec, LayerNames, TorchEncoder, check_options

_LAYERS = LayerNames(("head",), "blocks")
BLOCKS = EFFICIENTNET_BLOCKS
__all__ = ["BLOCKS", "EfficientNetLite", "IMAGENET_MEAN", "IMAGENET_STD"]


class EfficientNetLite(TorchEncoder):
    """Frozen EfficientNet-Lite0 features of the policy camera image (ImageNet normalisation)."""

    def __init__(self, spec: BackboneSpec):
        check_options(spec, ("layers",))
        self.spec = spec
        self.layers = _LAYERS.check(
            f"backbone {spec.name!r}", spec.options.get("layers", ("blocks.10", "head"))
        )
        _LAYERS.check_depth(f"backbone {spec.name!r}", self.layers, BLOCKS - 1)
        self._model = None

    def load(self):
        """Build the model and load the packaged ImageNet weights (no download, ever)."""
        if self._model is None:
            model = load_efficientnet(self.device)
            _LAYERS.check_depth(f"backbone {self.spec.name!r}", self.layers, len(model._blocks) - 1)
            self._model = model
        return self._model

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]:
        return efficientnet_features(
            self.load(), self.image_batch(frames, IMAGENET_MEAN, IMAGENET_STD), self.layers
        )
