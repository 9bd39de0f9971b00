"""The seed scheme: every random stream is a ``numpy.random.SeedSequence`` of config seeds and indices.

Episode seeds come from (base seed, suite/task, episode index); candidate seeds from (episode seed,
replan index, candidate index). Names are folded in with CRC32 so that seeds do not depend on the order of
tasks in a config.
"""

from __future__ import annotations

import hashlib
import zlib

import numpy as np

# Distinct stream tags, so that e.g. the perception error and the first chunk of an episode never share a
# stream even though both derive from the episode seed.
STREAM_PERCEPTION = 1
STREAM_ROLLOUT_CHUNK = 2
STREAM_CANDIDATE = 3
STREAM_RANDOM_CHOICE = 4  # the random strategy's pick among K candidates
STREAM_GREEDY_NOISE = 5  # a policy's standard decode: its noise per (episode, step)
STREAM_REPERCEPTION = 6  # the scripted expert's fresh perception error per (episode, step, object)


def name_key(name: str) -> int:
    """A stable 32-bit integer for a name (CRC32 of its UTF-8 bytes)."""
    return zlib.crc32(name.encode("utf-8"))


def history_key(previous: bytes, action) -> bytes:
    """The key of an executed action history extended by ``action`` (16-byte BLAKE2b chain over float32
    actions): equal keys mean the same actions since reset, so a planned branch is found by what ran."""
    return hashlib.blake2b(previous + np.asarray(action, np.float32).tobytes(), digest_size=16).digest()


def _seed_from(entropy: list[int]) -> int:
    state = np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0]
    return int(state >> np.uint64(1))  # 63 bits: fits an int64 column


def episode_seed(base_seed: int, suite: str, task: str, episode_index: int) -> int:
    """The seed of one episode: the same (base seed, task, index) always gives the same episode."""
    if episode_index < 0:
        raise ValueError(f"episode_index must be >= 0, got {episode_index}")
    return _seed_from([int(base_seed), name_key(f"{suite}/{task}"), int(episode_index)])


def candidate_seed(ep_seed: int, replan_index: int, candidate_index: int) -> int:
    """The seed of candidate ``candidate_index`` at replan ``replan_index`` of an episode."""
    return _seed_from([int(ep_seed), STREAM_CANDIDATE, int(replan_index), int(candidate_index)])


def generator(seed: int, *stream: int) -> np.random.Generator:
    """A PCG64 generator for ``seed`` and an optional stream path (tags and indices)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, stream)]))


def env_seed(ep_seed: int) -> int:
    """The 32-bit seed handed to LIBERO's ``env.seed`` (it calls ``np.random.seed``)."""
    return int(ep_seed % (2**32))
