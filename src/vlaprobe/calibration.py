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

import polars as pl

from . import seeds
from .policies import make_policy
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
