"""Feature extractors ("backbones") and their registry: the paper's baselines, frozen vision encoders and
language-conditioned features, the learned imitation policy's own layers, transformers VLMs/VLAs (OpenVLA),
and LeRobot VLAs (Pi0.5, SmolVLA). A config entry's ``kind`` is a key of :data:`BACKBONE_KINDS`."""

from __future__ import annotations

from typing import Any

from ..hub import ModelNotFoundError
from .base import Backbone, BackboneSpec
from .baselines import ObjectState, Progress, Proprio, RandomProjection, TaskOneHot, TimeToGo
from .efficientnet import EfficientNetLite
from .hf_vision import FAMILIES, HFVisionEncoder
from .hf_vlm import KINDS as VLM_KINDS
from .hf_vlm import HFVLMFeatures
from .language import GoalConditioned, InstructionEmbedding
from .learned_policy import LearnedPolicyFeatures
from .lerobot_vla import VLAFeatures

BACKBONE_KINDS: dict[str, type] = {
    "proprio": Proprio,
    "random_projection": RandomProjection,
    "progress": Progress,
    "time_to_go": TimeToGo,
    "task_onehot": TaskOneHot,
    "object_state": ObjectState,
    "efficientnet_lite0": EfficientNetLite,
    **{family: HFVisionEncoder for family in FAMILIES},
    "minilm": InstructionEmbedding,
    "goal_conditioned": GoalConditioned,
    "learned_policy": LearnedPolicyFeatures,
    **{kind: HFVLMFeatures for kind in VLM_KINDS},
    "pi05": VLAFeatures,
    "smolvla": VLAFeatures,
}


def make_backbone(entry: dict[str, Any] | BackboneSpec) -> Backbone:
    """Build a backbone from a config entry ``{name, kind, ...options}``; unknown kinds list the known."""
    spec = entry if isinstance(entry, BackboneSpec) else BackboneSpec.from_config(entry)
    if spec.kind not in BACKBONE_KINDS:
        raise KeyError(
            f"unknown backbone kind {spec.kind!r} (backbone {spec.name!r}); "
            f"known kinds: {', '.join(BACKBONE_KINDS)}"
        )
    cls = BACKBONE_KINDS[spec.kind]
    return cls(spec, make_backbone) if getattr(cls, "composite", False) else cls(spec)


def takes_instruction(backbone: Backbone) -> bool:
    """Whether a backbone reads the instruction (a goal swap can move its features)."""
    return "instruction" in backbone.columns


def backbone_threads(backbone: Backbone) -> int:
    """Threads a backbone's job should get: its ``threads`` option, else its kind's default (baselines 1)."""
    return int(backbone.spec.options.get("threads", getattr(backbone, "default_threads", 1)))


__all__ = [
    "backbone_threads",
    "BACKBONE_KINDS",
    "Backbone",
    "BackboneSpec",
    "make_backbone",
    "ModelNotFoundError",
    "takes_instruction",
]
