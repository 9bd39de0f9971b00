"""LeRobot VLAs (Pi0.5, SmolVLA) as frozen models, the ``vla`` extra, in LeRobot's own layout.

``configuration`` (what to load), ``loading`` (strict local loading that refuses random weights),
``model`` (batches, seeded chunks, prefix features of a loaded model) and one adapter file per model kind
(``pi05``, ``smolvla``): where that kind keeps its image preprocessing, vision tower, VLM text stack and
prefix pass. Adding a LeRobot model is one adapter file and its line in ``adapters.ADAPTERS``. The online
policy (``policies.vla``) and the feature backbone (``backbones.lerobot_vla``) share one loaded model.
Nothing here imports torch or LeRobot until a model is loaded.
"""

from .adapters import ADAPTERS, VLA_KINDS, VLAAdapter, adapter
from .configuration import STATE_DIM, RandomWeightsError, VLAConfig, VLAUnavailableError
from .loading import load_vla, require_lerobot
from .model import LoadedVLA

__all__ = [
    "ADAPTERS",
    "STATE_DIM",
    "VLA_KINDS",
    "LoadedVLA",
    "RandomWeightsError",
    "VLAAdapter",
    "VLAConfig",
    "VLAUnavailableError",
    "adapter",
    "load_vla",
    "require_lerobot",
]
