"""A LeRobot VLA (``vlaprobe.vla``) behind the Policy protocol: seeded candidates in one batch, greedy as one
standard draw."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..vla import LoadedVLA, VLAConfig, load_vla
from .base import EpisodeContext, greedy_generator


class VLAPolicy:
    """A LeRobot VLA behind the Policy protocol.

    ``sample_chunk`` draws the flow-matching noise from the generator it is given and passes it explicitly;
    ``sample_chunks`` does K candidates in one batched call. ``greedy_chunk`` is the policy's standard
    decode (noise from a standard normal), with the noise from the episode seed and the step, so a rerun
    reproduces it.
    """

    def __init__(self, task: str, cfg: VLAConfig):
        self.task, self.cfg = task, cfg
        self.name = cfg.kind
        self.reads_images = True
        self._vla: LoadedVLA | None = None
        self._episode: EpisodeContext | None = None

    @property
    def vla(self) -> LoadedVLA:
        if self._vla is None:  # temperature only scales sampling noise: the model is shared across it
            self._vla = load_vla(dataclasses.replace(self.cfg, temperature=1.0))
        return self._vla

    @property
    def chunk_size(self) -> int:
        return self.vla.chunk_size

    def reset(self, episode: EpisodeContext) -> None:
        self._episode = episode

    def _batch(self, obs: dict[str, Any], n: int) -> dict:
        missing = [c for c in self.cfg.cameras if c not in obs["images"]]
        if missing:
            raise ValueError(
                f"{self.name}: the observation has no image from camera(s) {missing}; render them "
                f"(rollouts/online `cameras`)"
            )
        return self.vla.batch(
            [obs["images"]] * n,
            np.repeat(np.asarray(obs["state"])[None], n, axis=0),
            [obs["instruction"]] * n,
        )

    def sample_chunks(
        self, obs: dict[str, Any], rngs: list[np.random.Generator], temperature: float | None = None
    ) -> np.ndarray:
        """K chunks (K, chunk_size, 7) in one batched call, candidate k's noise drawn from ``rngs[k]``."""
        temp = self.cfg.temperature if temperature is None else temperature
        noise = np.stack([self.vla.noise(rng, temp) for rng in rngs])
        return self.vla.sample(self._batch(obs, len(rngs)), noise)

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return self.sample_chunks(obs, [rng])[0]

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        return self.sample_chunks(obs, [greedy_generator(self._episode, obs)], temperature=1.0)[0]
