"""Feature extractors ("backbones") and their registry: the paper's baselines now, frozen encoders next."""

from __future__ import annotations

from typing import Any

from .base import Backbone, BackboneSpec
from .baselines import ObjectState, Progress, Proprio, RandomProjection, TaskOneHot, TimeToGo

BACKBONE_KINDS: dict[str, type] = {
    "proprio": Proprio,
    "random_projection": RandomProjection,
    "progress": Progress,
    "time_to_go": TimeToGo,
    "task_onehot": TaskOneHot,
    "object_state": ObjectState,
}


def make_backbone(entry: dict[str, Any] | BackboneSpec) -> Backbone:
    """Build a backbone from a config entry ``{name, kind, ...options}``; unknown kinds list the known."""
    spec = entry if isinstance(entry, BackboneSpec) else BackboneSpec.from_config(entry)
    if spec.kind not in BACKBONE_KINDS:
        raise KeyError(f"unknown backbone kind {spec.kind!r} (backbone {spec.name!r}); "
                       f"known kinds: {', '.join(BACKBONE_KINDS)}")
    return BACKBONE_KINDS[spec.kind](spec)


__all__ = ["BACKBONE_KINDS", "Backbone", "BackboneSpec", "make_backbone"]
