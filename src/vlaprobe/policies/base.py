"""The Policy protocol that every policy of the online stage implements (scripted experts, VLAs)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class EpisodeContext:
    """What a policy may know about the episode it starts: the task, the seed, and the env itself.

    ``env`` is there for privileged policies (scripted experts read object poses from the scene); learned
    policies must use only the observations.
    """

    suite: str
    task: str
    instruction: str
    init_index: int
    episode_seed: int
    env: Any = field(default=None, repr=False, compare=False)


def greedy_generator(episode: EpisodeContext | None, obs: dict[str, Any]) -> np.random.Generator:
    """The noise of a noise-driven policy's standard decode: one draw seeded by (episode seed, step), so greedy
    is reproducible and is one sample of the same sampler as the candidates."""
    from .. import seeds

    seed = 0 if episode is None else episode.episode_seed
    return seeds.generator(seed, seeds.STREAM_GREEDY_NOISE, int(obs["t"]))


@runtime_checkable
class Policy(Protocol):
    """A chunking policy: each call returns an (H, 7) action chunk for the current observation.

    ``greedy_chunk`` is the policy's standard decode; ``sample_chunk`` draws a chunk with all its randomness
    from ``rng``, so that the same generator state always gives the same chunk. Neither call may depend on
    how many times it was called before for the same observation: the online selector samples K
    candidates from one observation.
    """

    name: str
    chunk_size: int
    reads_images: bool  # whether its chunks read the camera images (then callers render before asking)

    def reset(self, episode: EpisodeContext) -> None: ...

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray: ...

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray: ...


def chunk_prefix(chunk, n: int) -> np.ndarray:
    """The first ``n`` actions of a chunk (float32), refused where the chunk is shorter: executing fewer actions
    than ``h`` or ``replan_every`` says would make every record of the replan wrong."""
    actions = np.asarray(chunk, np.float32)
    if len(actions) < n:
        raise ValueError(
            f"the policy returned a chunk of {len(actions)} action(s), but {n} are executed per replan "
            f"(online h / rollouts.replan_every): lower it to at most the policy's chunk"
        )
    return actions[:n]
