"""What to load: a hashable ``VLAConfig`` (the key of the per-process model cache) and the errors loading raises."""

from __future__ import annotations

from dataclasses import dataclass

from .adapters import ADAPTERS

STATE_DIM = 8  # the LIBERO state of openpi/LeRobot, the first 8 entries of the rollouts' proprio


class VLAUnavailableError(ImportError):
    """The ``vla`` extra (LeRobot 0.6.1, Python >= 3.12) is not installed."""


class RandomWeightsError(RuntimeError):
    """A checkpoint whose weights did not load: the model would run randomly initialised."""


@dataclass(frozen=True)
class VLAConfig:
    """Which LeRobot VLA to load and how: a hashable key of the per-process model cache."""

    kind: str
    model: str
    device: str = "cpu"
    cameras: tuple[str, ...] = ("agentview",)
    tokenizer: str | None = None  # a local tokenizer directory replacing the checkpoint's
    vlm: str | None = None  # SmolVLA: a local SmolVLM directory replacing ``vlm_model_name``
    temperature: float = 1.0  # scale of the sampled candidates' noise (greedy keeps 1: the standard decode)
    num_inference_steps: int | None = None
    revision: str | None = None
    allow_random_weights: bool = False  # tests only: accept a checkpoint whose weights did not load

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        if self.kind not in ADAPTERS:
            raise ValueError(f"unknown VLA kind {self.kind!r}; known: {', '.join(ADAPTERS)}")
        if not self.model:
            raise ValueError(
                f"{self.kind}: option `model` (a local checkpoint directory or a model id in the "
                f"local Hugging Face cache) is required"
            )
        if not self.cameras:
            raise ValueError(f"{self.kind}: `cameras` must name at least one env camera")
        if not self.temperature > 0:
            raise ValueError(f"{self.kind}: temperature must be > 0, got {self.temperature}")
