"""The learned imitation policy of the CPU protocol: a small conditional flow-matching policy trained here by
behaviour cloning on the scripted experts' successful episodes, on frozen EfficientNet-Lite0 features of the
agent view, the proprioception and the instruction's MiniLM embedding.

``model`` (architecture, sampling, checkpoint files), ``data`` (its input rows, demonstration chunks) and
``train`` (seeded flow-matching training). The online policy (``policies.learned``) and the feature backbone
(``backbones.learned_policy``) read one checkpoint. Nothing here imports torch until a model is built.
"""

from .data import Demonstrations, ObservationEncoder, chunk_targets, load_demonstrations
from .model import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    Dims,
    LearnedPolicyConfig,
    LearnedPolicyModel,
    load_model,
    read_checkpoint,
)
from .train import describe, run_training, train_policy

__all__ = [
    "CHECKPOINT_FORMAT",
    "CheckpointError",
    "Demonstrations",
    "Dims",
    "LearnedPolicyConfig",
    "LearnedPolicyModel",
    "ObservationEncoder",
    "chunk_targets",
    "describe",
    "load_demonstrations",
    "load_model",
    "read_checkpoint",
    "run_training",
    "train_policy",
]
