"""The learned imitation policy (``vlaprobe.learned``) behind the Policy protocol, with the contract of
``VLAPolicy``: K seeded noises in one batched ODE solve, greedy as one standard draw seeded per (episode, step),
``temperature`` scaling the candidates' noise."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..learned import LearnedPolicyModel, ObservationEncoder, load_model
from ..learned.model import ACTION_DIM
from .base import EpisodeContext, greedy_generator


@dataclass(frozen=True)
class LearnedOptions:
    """Config options of policy ``learned``."""

    checkpoint: str = ""  # the trained policy file (the DAG's: results/policies/learned/policy.pt)
    temperature: float = 1.0  # scale of the candidates' noise (greedy always draws at 1)

    def __post_init__(self) -> None:
        if not self.checkpoint:
            raise ValueError("policy learned: option `checkpoint` (the trained policy file) is required")
        if self.temperature < 0:
            raise ValueError(f"policy learned: temperature must be >= 0, got {self.temperature}")


class LearnedPolicy:
    """A trained flow-matching chunk policy; the checkpoint is read on first use."""

    name = "learned"
    reads_images = True

    def __init__(self, task: str, cfg: LearnedOptions):
        self.task, self.cfg = task, cfg
        self._model: LearnedPolicyModel | None = None
        self._encoder: ObservationEncoder | None = None
        self._episode: EpisodeContext | None = None
        self._cached: tuple[Any, np.ndarray] | None = None  # (observation key, its input row)

    def _load(self) -> tuple[LearnedPolicyModel, ObservationEncoder]:
        """The model and its input encoder, built on first use (on the CPU, with the torch threads its job
        set: the policy sets none)."""
        if self._model is None or self._encoder is None:
            self._model = load_model(self.cfg.checkpoint, f"policy learned ({self.task})")
            self._encoder = ObservationEncoder(self._model.cfg.image_layers)
        return self._model, self._encoder

    @property
    def model(self) -> LearnedPolicyModel:
        return self._load()[0]

    @property
    def chunk_size(self) -> int:
        return self.model.cfg.chunk_size

    def reset(self, episode: EpisodeContext) -> None:
        self._episode, self._cached = episode, None

    def inputs(self, obs: dict[str, Any]) -> np.ndarray:
        """The observation's input row; the K candidates of one replan share one encoder pass."""
        if self._episode is None:
            raise ValueError("policy learned: reset() it with the episode before asking for chunks")
        key = (id(self._episode), int(obs["t"]), obs.get("action_history"))
        if self._cached is None or self._cached[0] != key:
            self._cached = (key, self._load()[1].observation(obs))
        return self._cached[1]

    def sample_chunks(
        self, obs: dict[str, Any], rngs: list[np.random.Generator], temperature: float | None = None
    ) -> np.ndarray:
        """K chunks (K, H, 7) in one batched ODE solve, candidate k's noise drawn from ``rngs[k]``."""
        temp = self.cfg.temperature if temperature is None else temperature
        shape = (self.chunk_size, ACTION_DIM)
        noise = np.stack([rng.standard_normal(shape, dtype=np.float32) * np.float32(temp) for rng in rngs])
        return self.model.sample(self.inputs(obs), noise)

    def save_state(self) -> None:
        """Nothing to save: the policy is a function of its observation and noise (scorer diagnostics branch it)."""
        return None

    def load_state(self, state: None) -> None:
        self._cached = None

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return self.sample_chunks(obs, [rng])[0]

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        return self.sample_chunks(obs, [greedy_generator(self._episode, obs)], temperature=1.0)[0]
