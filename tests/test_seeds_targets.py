"""The seed scheme and the Monte-Carlo targets."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.targets import progress, time_to_go, value_mc


def test_episode_seeds_are_stable_distinct_and_int64():
    a = seeds.episode_seed(1111, "libero_goal", "turn_on_the_stove", 0)
    assert a == seeds.episode_seed(1111, "libero_goal", "turn_on_the_stove", 0)
    others = {seeds.episode_seed(s, "libero_goal", t, i) for s in (1111, 2222)
              for t in ("turn_on_the_stove", "put_the_bowl_on_the_plate") for i in range(50)}
    assert len(others) == 200 and all(0 <= x < 2**63 for x in others)
    with pytest.raises(ValueError):
        seeds.episode_seed(0, "libero_goal", "x", -1)


def test_candidate_seeds_depend_on_replan_and_candidate():
    ep = seeds.episode_seed(4444, "libero_goal", "push_the_plate_to_the_front_of_the_stove", 7)
    grid = {seeds.candidate_seed(ep, r, k) for r in range(20) for k in range(16)}
    assert len(grid) == 320
    assert seeds.candidate_seed(ep, 3, 5) == seeds.candidate_seed(ep, 3, 5)


def test_generators_are_reproducible_streams():
    a = seeds.generator(5, seeds.STREAM_ROLLOUT_CHUNK, 0).normal(size=4)
    b = seeds.generator(5, seeds.STREAM_ROLLOUT_CHUNK, 0).normal(size=4)
    c = seeds.generator(5, seeds.STREAM_ROLLOUT_CHUNK, 1).normal(size=4)
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_value_mc_follows_the_paper():
    v = value_mc(4, True, gamma=0.5)
    assert np.array_equal(v, [0.125, 0.25, 0.5, 1.0])
    assert np.array_equal(value_mc(3, False), np.zeros(3))
    assert value_mc(150, True)[0] == pytest.approx(0.99**149)
    assert np.allclose(progress(4), [0, 0.25, 0.5, 0.75]) and np.allclose(time_to_go(4), [1, 0.75, 0.5, 0.25])
    with pytest.raises(ValueError):
        value_mc(3, True, gamma=0.0)
