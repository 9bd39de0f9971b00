"""Selection strategies of the online stage (paper section 3.4, Procedure 1), one small class each.

At every replan a strategy returns the h-action prefix the real episode executes. ``greedy`` decodes one
chunk; ``random`` samples the K candidates and picks one uniformly; ``value`` restores the snapshot per
candidate, rolls its prefix out, records short-rollout success, accumulated reward r_k and the probe
score s_k of the resulting observation, picks the successful candidate with the largest s_k if any, else
argmax z(r_k) + z(s_k); ``probe_only`` (argmax s_k, success first) and ``reward_only`` (argmax r_k,
success first) are ablations that show what the probe adds over the simulator's reward.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import seeds
from ..policies import chunk_prefix
from .branches import BranchPool


def zscore(v: np.ndarray) -> np.ndarray:
    """Standardize within the candidate set; a set with no spread maps to zeros (it cannot rank)."""
    v = np.asarray(v, np.float64)
    sd = v.std()
    return np.zeros_like(v) if sd == 0 or not np.isfinite(sd) else (v - v.mean()) / sd


def first_argmax(v: np.ndarray) -> int:
    """Index of the largest value, the lowest index among ties (deterministic)."""
    return int(np.flatnonzero(v == np.max(v))[0])


@dataclass
class Replan:
    """What one replan decided, for the per-replan table and the time breakdown."""

    prefix: np.ndarray
    chosen: int = -1  # candidate index; -1 for greedy
    n_success: int = 0  # candidates whose short rollout succeeded
    scores: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    end_state: Any = None  # (snapshot, observation) after the chosen branch (value strategies)
    times: dict[str, float] = field(default_factory=dict)
    ends: list[dict] = field(default_factory=list, repr=False)  # each candidate's end observation (branching)
    successes: list[bool] = field(default_factory=list)  # each candidate's branch ended in success


class Greedy:
    """The policy's decoded chunk, no candidates."""

    name = "greedy"
    needs_probe = False
    branches = False

    def replan(
        self, env, policy, obs, ep_seed: int, r: int, K: int, h: int, scorer=None, branches=None
    ) -> Replan:
        t0 = time.perf_counter()
        chunk = chunk_prefix(policy.greedy_chunk(obs), h)
        return Replan(prefix=chunk, times={"policy_s": time.perf_counter() - t0})


def sample_candidates(policy, obs, ep_seed: int, r: int, K: int, h: int) -> list[np.ndarray]:
    """K candidate prefixes, candidate k drawn from the generator of (episode seed, replan r, k); in one
    batched call where the policy has ``sample_chunks`` (the VLAs), else K calls of ``sample_chunk``."""
    rngs = [seeds.generator(seeds.candidate_seed(ep_seed, r, k)) for k in range(K)]
    if hasattr(policy, "sample_chunks"):
        return [chunk_prefix(c, h) for c in policy.sample_chunks(obs, rngs)]
    return [chunk_prefix(policy.sample_chunk(obs, rng), h) for rng in rngs]


class RandomChoice:
    """The same K candidates as ``value``; one chosen uniformly by a seeded draw."""

    name = "random"
    needs_probe = False
    branches = False

    def replan(
        self, env, policy, obs, ep_seed: int, r: int, K: int, h: int, scorer=None, branches=None
    ) -> Replan:
        t0 = time.perf_counter()
        cands = sample_candidates(policy, obs, ep_seed, r, K, h)
        k = int(seeds.generator(ep_seed, seeds.STREAM_RANDOM_CHOICE, r).integers(K))
        return Replan(prefix=cands[k], chosen=k, times={"policy_s": time.perf_counter() - t0})


class ValueGuided:
    """Procedure 1: every candidate branched from the same snapshot, scored, and the choice committed by
    restoring the chosen branch's end state (bit-identical to re-executing it: snapshots are exact)."""

    name = "value"
    needs_probe = True
    branches = True  # runs simulator branches (a job may give it a BranchPool of worker processes)

    def rank(self, success: np.ndarray, rewards: np.ndarray, scores: np.ndarray) -> int:
        if success.any():
            return int(np.flatnonzero(success)[first_argmax(scores[success])])
        return first_argmax(zscore(rewards) + zscore(scores))

    def replan(
        self,
        env,
        policy,
        obs,
        ep_seed: int,
        r: int,
        K: int,
        h: int,
        scorer=None,
        branches: BranchPool | None = None,
    ) -> Replan:
        """``branches`` runs the K simulator branches (serially in this process where None)."""
        times = {"policy_s": 0.0, "sim_s": 0.0, "render_s": 0.0, "features_s": 0.0, "scoring_s": 0.0}
        t0 = time.perf_counter()
        cands = sample_candidates(policy, obs, ep_seed, r, K, h)
        times["policy_s"] += time.perf_counter() - t0
        pool = branches or BranchPool(None)
        runs, branch_times = pool.branch(env, cands)
        for key, v in branch_times.items():
            times[key] += v
        observations = [b.obs for b in runs]
        success = np.array([b.success for b in runs], bool)
        rewards = np.array([b.reward for b in runs], np.float64)
        scores = np.zeros(K)
        if self.needs_probe:
            scores, score_times = scorer.score(observations)  # one batched feature extraction
            for key, v in score_times.items():
                times[key] += v
        k = self.rank(success, rewards, scores)
        t1 = time.perf_counter()
        end_state = pool.commit(env, cands, runs, k)
        times["sim_s"] += time.perf_counter() - t1
        return Replan(
            prefix=cands[k],
            chosen=k,
            n_success=int(success.sum()),
            scores=scores.tolist(),
            rewards=rewards.tolist(),
            end_state=end_state,
            times=times,
            ends=observations,
            successes=success.tolist(),
        )


class ProbeOnly(ValueGuided):
    """Ablation: successful candidates first, then the largest probe score alone."""

    name = "probe_only"

    def rank(self, success, rewards, scores):
        pool = success if success.any() else np.ones_like(success)
        return int(np.flatnonzero(pool)[first_argmax(scores[pool])])


class RewardOnly(ValueGuided):
    """Ablation: successful candidates first, then the largest accumulated reward; no probe."""

    name = "reward_only"
    needs_probe = False

    def rank(self, success, rewards, scores):
        pool = success if success.any() else np.ones_like(success)
        return int(np.flatnonzero(pool)[first_argmax(rewards[pool])])


STRATEGIES = {cls.name: cls for cls in (Greedy, RandomChoice, ValueGuided, ProbeOnly, RewardOnly)}


def needs_probe(name: str) -> bool:
    """Whether strategy ``name`` scores candidates with a probe (its jobs need the probe file)."""
    return make_strategy(name).needs_probe


def make_strategy(name: str):
    if name not in STRATEGIES:
        raise ValueError(f"unknown strategy {name!r}; known strategies: {', '.join(STRATEGIES)}")
    return STRATEGIES[name]()
