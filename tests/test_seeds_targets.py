"""The seed scheme and the Monte-Carlo targets."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.targets import progress, time_to_go, value_mc

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def test_episode_seeds_are_stable_distinct_and_int64():
    a = seeds.episode_seed(1111, "libero_goal", "turn_on_the_stove", 0)
    assert a == seeds.episode_seed(1111, "libero_goal", "turn_on_the_stove", 0)
    others = {
        seeds.episode_seed(s, "libero_goal", t, i)
        for s in (1111, 2222)
        for t in ("turn_on_the_stove", "put_the_bowl_on_the_plate")
        for i in range(50)
    }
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


def test_greedy_and_candidate_streams_are_disjoint():
    """The greedy decode's noise (episode seed, greedy tag, step) and the candidates' (candidate seed of
    episode, replan, k) are different SeedSequence entropies, pinned here from SeedSequence directly, and no
    first draw of one episode's 300 greedy steps equals any of its 60 x 16 candidates' first draws."""
    ep = seeds.episode_seed(1111, "libero_goal", "open_the_middle_drawer_of_the_cabinet", 0)
    cand = np.random.SeedSequence([ep, seeds.STREAM_CANDIDATE, 2, 3]).generate_state(1, np.uint64)[
        0
    ] >> np.uint64(1)
    assert seeds.candidate_seed(ep, 2, 3) == int(cand)
    g = seeds.generator(ep, seeds.STREAM_GREEDY_NOISE, 10).random(3)
    assert np.array_equal(
        g, np.random.default_rng(np.random.SeedSequence([ep, seeds.STREAM_GREEDY_NOISE, 10])).random(3)
    )
    greedy = {seeds.generator(ep, seeds.STREAM_GREEDY_NOISE, t).integers(2**63) for t in range(300)}
    cands = {
        seeds.generator(seeds.candidate_seed(ep, r, k)).integers(2**63) for r in range(60) for k in range(16)
    }
    assert len(greedy) == 300 and len(cands) == 960 and not greedy & cands
    assert (
        len(
            {
                seeds.STREAM_PERCEPTION,
                seeds.STREAM_ROLLOUT_CHUNK,
                seeds.STREAM_CANDIDATE,
                seeds.STREAM_RANDOM_CHOICE,
                seeds.STREAM_GREEDY_NOISE,
                seeds.STREAM_REPERCEPTION,
            }
        )
        == 6
    )


def test_value_mc_follows_the_paper():
    v = value_mc(4, True, gamma=0.5)
    assert np.array_equal(v, [0.125, 0.25, 0.5, 1.0])
    assert np.array_equal(value_mc(3, False), np.zeros(3))
    assert value_mc(150, True)[0] == pytest.approx(0.99**149)
    assert np.allclose(progress(4), [0, 0.25, 0.5, 0.75]) and np.allclose(time_to_go(4), [1, 0.75, 0.5, 0.25])
    with pytest.raises(ValueError):
        value_mc(3, True, gamma=0.0)


def test_episode_seeds_are_pinned_across_processes():
    """An episode seed is SeedSequence([base, CRC32(suite/task), index]) folded to 63 bits, computed here
    from numpy and zlib, and the same in a fresh process with another string-hash seed."""
    import subprocess
    import sys
    import zlib

    want = int(
        np.random.SeedSequence([2222, zlib.crc32(b"libero_goal/turn_on_the_stove"), 5]).generate_state(
            1, np.uint64
        )[0]
        >> np.uint64(1)
    )
    assert (
        seeds.episode_seed(2222, "libero_goal", "turn_on_the_stove", 5) == want == 6340012236476516062
    )  # pinned
    code = (
        "from vlaprobe import seeds; print(seeds.episode_seed(2222, 'libero_goal', 'turn_on_the_stove', 5))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "12345", "PATH": ""},
    ).stdout
    assert int(out) == want


def test_streams_of_one_episode_are_uncorrelated():
    """Over 4000 episode seeds, the first normal draws of the perception, rollout-chunk, greedy and candidate
    streams are pairwise uncorrelated (|r| < 0.06, about 4 standard errors)."""
    eps = [seeds.episode_seed(0, "libero_goal", "t", i) for i in range(4000)]
    draws = np.array(
        [
            [
                seeds.generator(e, seeds.STREAM_PERCEPTION, 0).normal(),
                seeds.generator(e, seeds.STREAM_ROLLOUT_CHUNK, 0).normal(),
                seeds.generator(e, seeds.STREAM_GREEDY_NOISE, 0).normal(),
                seeds.generator(seeds.candidate_seed(e, 0, 0)).normal(),
            ]
            for e in eps
        ]
    )
    r = np.corrcoef(draws.T)
    assert np.abs(r[np.triu_indices(4, 1)]).max() < 0.06
