"""Temperature calibration of a stochastic policy: success rate against temperature, per task.

Physics only (no rendering), first ``n_init`` official initial states, one episode each, for both decodes:
``greedy`` (the noise-free recipe under the episode's perception error, which the temperature scales) and
``sample`` (every chunk drawn with ``sample_chunk``). A config can then ask for a regime ("greedy about 35%
on the hard tasks") by reading the table.
"""

from __future__ import annotations

import logging
import time
from typing import Iterable

import numpy as np
import polars as pl

from . import seeds
from .policies import EpisodeContext, make_policy
from .rollouts import run_episode

log = logging.getLogger(__name__)


def calibrate(suite: str, tasks: Iterable[str], temperatures: Iterable[float], *, n_init: int = 10,
              seed: int = 0, modes: Iterable[str] = ("greedy", "sample"), replan_every: int = 5,
              max_steps: int | None = None, policy: str = "scripted_expert", **policy_options) -> pl.DataFrame:
    """One row per (task, temperature, mode): episodes, successes, success rate, mean steps of successes."""
    from .sim import make_env

    rows = []
    for task in tasks:
        env = make_env(suite, task, cameras=(), max_steps=max_steps)
        for temp in temperatures:
            pol = make_policy(policy, task, **{**policy_options, "temperature": float(temp)})
            for mode in modes:
                t0 = time.perf_counter()
                wins, steps = 0, []
                for i in range(n_init):
                    ep_seed = seeds.episode_seed(seed, suite, task, i)
                    ep = run_episode(env, pol, suite=suite, task=task, episode_index=i, ep_seed=ep_seed,
                                     init_index=i % env.n_init_states, replan_every=replan_every, mode=mode,
                                     record=False)
                    wins += ep.success
                    if ep.success:
                        steps.append(ep.T)
                rows.append({"suite": suite, "task": task, "temperature": float(temp), "mode": mode,
                             "episodes": n_init, "successes": wins, "success_rate": wins / n_init,
                             "mean_steps_success": sum(steps) / len(steps) if steps else None})
                log.info("%s T=%.2f %s: %d/%d successes (%.0f s)", task, temp, mode, wins, n_init,
                         time.perf_counter() - t0)
        env.close()
    return pl.DataFrame(rows)


def _run_prefix(env, obs, actions):
    """Execute ``actions`` until success or the episode cap; returns (obs, done, success)."""
    for action in actions:
        obs, _, ok, _ = env.step(action, render=False)
        if ok or env.t >= env.max_steps:
            return obs, True, bool(ok)
    return obs, False, False


def _greedy_step(env, pol, obs, h: int):
    """Execute the first ``h`` actions of the greedy chunk; returns (obs, done, success)."""
    return _run_prefix(env, obs, np.asarray(pol.greedy_chunk(obs), np.float32)[:h])


def _finish_greedy(env, pol, obs, h: int) -> bool:
    done, ok = False, bool(obs["success"])
    while not (done or ok):
        obs, done, ok = _greedy_step(env, pol, obs, h)
    return ok


def rescue_table(suite: str, task: str, *, n_init: int = 10, K: int = 16, h: int = 5,
                 points: str | Iterable[float] = "phases", seed: int = 0, max_steps: int | None = None,
                 policy: str = "scripted_expert", **policy_options) -> pl.DataFrame:
    """Whether best-of-K can help where greedy fails. For each of the first ``n_init`` official states the
    greedy episode at the online cadence (the first ``h`` actions of each greedy chunk); where it fails, at
    the chosen replans each of the K candidate prefixes the online selector would sample there (same
    candidate seeds) is executed from an exact snapshot and followed by greedy decoding to the end. One row
    per (state, replan): ``rescued`` = branches that end in success. Replans: ``"phases"``, those whose greedy
    prefix enters a new recipe phase (where a sampled chunk's grasp, placement and timing perturbations take
    hold), or fractions of the failed episode. Physics only, no rendering."""
    from .sim import make_env

    env = make_env(suite, task, cameras=(), max_steps=max_steps)
    pol = make_policy(policy, task, **policy_options)
    rows = []
    for i in range(n_init):
        t0 = time.perf_counter()
        ep_seed = seeds.episode_seed(seed, suite, task, i)
        init = i % env.n_init_states
        obs = env.reset(init, seeds.env_seed(ep_seed))
        pol.reset(EpisodeContext(suite, task, env.instruction, init, ep_seed, env))
        saved, done, ok = [(env.snapshot(), pol.save_state(), obs)], False, bool(obs["success"])
        phases = [getattr(pol, "phase", "")]
        while not (done or ok):
            obs, done, ok = _greedy_step(env, pol, obs, h)
            saved.append((env.snapshot(), pol.save_state(), obs))
            phases.append(getattr(pol, "phase", ""))
        base = {"task": task, "init_index": init, "episode_seed": ep_seed, "greedy_success": ok,
                "greedy_steps": env.t}
        if ok:
            rows.append(base | {"replan": None, "t": None, "K": K, "rescued": None})
            continue
        if points == "phases":
            # the expert commits an executed prefix when asked for the next chunk: phases[r + 2] is the
            # phase after replan r's prefix, phases[r + 1] the one before it
            replans = [r for r in range(len(saved) - 1) if r + 2 < len(phases) and phases[r + 2] != phases[r + 1]]
        else:
            replans = sorted({min(int(p * (len(saved) - 1)), len(saved) - 2) for p in points})
        if not replans:
            rows.append(base | {"replan": None, "t": None, "K": K, "rescued": None})
        rescued = []
        for r in replans:
            snap, state, obs_r = saved[r]
            wins = 0
            for k in range(K):
                env.restore(snap, render=False)
                pol.load_state(state)
                cand = np.asarray(pol.sample_chunk(obs_r, seeds.generator(seeds.candidate_seed(ep_seed, r, k))),
                                  np.float32)[:h]
                obs, done, ok = _run_prefix(env, obs_r, cand)
                wins += ok or (not done and _finish_greedy(env, pol, obs, h))
            rows.append(base | {"replan": r, "t": r * h, "K": K, "rescued": wins})
            rescued.append(wins)
        log.info("%s state %d: greedy failed; rescued by K=%d candidates at replans %s: %s (%.0f s)", task, init,
                 K, replans, rescued, time.perf_counter() - t0)
    env.close()
    return pl.DataFrame(rows, infer_schema_length=None)


def rescue_summary(table: pl.DataFrame) -> str:
    """One line over a ``rescue_table``: greedy successes, and where greedy fails, the branches that succeed."""
    states = table["init_index"].n_unique()
    failed = table.filter(~pl.col("greedy_success"))
    branches = int((failed["K"] * failed["rescued"].is_not_null()).sum())
    return (f"greedy {states - failed['init_index'].n_unique()}/{states} successes; where greedy fails, "
            f"{int(failed['rescued'].sum() or 0)}/{branches} candidate branches succeed "
            f"({(failed['rescued'] > 0).sum()}/{failed.height} replans with at least one)")
