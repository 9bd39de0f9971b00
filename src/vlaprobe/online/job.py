"""Online selection jobs: one (family, server, task, strategy) runs its episodes with durable journaling.

Episode ``i`` of a server has its seed from (server seed, suite/task, i) and official initial state
``i % n_init``, so every strategy of a paired unit (family, server, task, episode index) starts from the
same state with the same seed, and random and value-guided runs see the same candidate sets.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import time
from dataclasses import dataclass, field
from typing import Any

import pyarrow as pa

from .. import __version__, seeds
from ..journal import EpisodeJournal
from ..policies import EpisodeContext, make_policy
from .strategies import make_strategy

log = logging.getLogger(__name__)

TIME_KEYS = ("policy_s", "sim_s", "render_s", "features_s", "scoring_s")

EPISODE_SCHEMA = pa.schema([
    ("family", pa.string()), ("server", pa.string()), ("server_seed", pa.int64()), ("suite", pa.string()),
    ("task", pa.string()), ("episode_index", pa.int32()), ("episode_seed", pa.int64()),
    ("init_index", pa.int32()), ("strategy", pa.string()), ("K", pa.int32()), ("h", pa.int32()),
    ("temperature", pa.float64()), ("success", pa.bool_()), ("steps", pa.int32()), ("replans", pa.int32()),
    ("wall_s", pa.float64()), *((k, pa.float64()) for k in TIME_KEYS),
])
REPLAN_SCHEMA = pa.schema([
    ("family", pa.string()), ("server", pa.string()), ("task", pa.string()), ("episode_index", pa.int32()),
    ("strategy", pa.string()), ("replan", pa.int32()), ("t", pa.int32()), ("chosen", pa.int32()),
    ("n_success", pa.int32()), ("scores", pa.list_(pa.float64())), ("rewards", pa.list_(pa.float64())),
])


@dataclass(frozen=True)
class OnlineJob:
    """Everything that determines one online job's episodes (a rerun trigger; nothing volatile)."""

    family: str
    server: str
    server_seed: int
    suite: str
    task: str
    strategy: str
    episodes: int
    K: int = 16
    h: int = 5
    policy: str = "scripted_expert"
    policy_options: dict[str, Any] = field(default_factory=dict)
    cameras: tuple[str, ...] = ("agentview",)
    height: int = 128
    width: int = 128
    max_steps: int = 300
    settle_steps: int = 10
    render_backend: str = "egl"
    probe: dict[str, Any] | None = None  # {backbone: entry, layer, path} for strategies that score
    threads: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        strategy = make_strategy(self.strategy)
        if self.K < 1 or self.h < 1 or self.episodes < 1:
            raise ValueError(f"need K, h, episodes >= 1; got {self.K}, {self.h}, {self.episodes}")
        if strategy.needs_probe and not self.probe:
            raise ValueError(f"strategy {self.strategy!r} needs a probe (online.probe / probes.primary)")

    def fingerprint(self) -> str:
        d = dataclasses.asdict(self)
        d.pop("threads")
        blob = json.dumps(d, sort_keys=True, default=list)
        return hashlib.sha256(f"{__version__}|{blob}".encode()).hexdigest()[:16]


def run_online_episode(env, policy, strategy, job: OnlineJob, episode_index: int, scorer=None):
    """One episode under ``strategy``: returns its record (the online-episode contract) and replan rows."""
    ep_seed = seeds.episode_seed(job.server_seed, job.suite, job.task, episode_index)
    init_index = episode_index % env.n_init_states
    t0 = time.perf_counter()
    obs = env.reset(init_index, seeds.env_seed(ep_seed))
    policy.reset(EpisodeContext(job.suite, job.task, env.instruction, init_index, ep_seed, env))
    times = dict.fromkeys(TIME_KEYS, 0.0)
    replans: list[dict[str, Any]] = []
    success, r = bool(obs["success"]), 0
    while not success and env.t < env.max_steps:
        t_before = env.t
        plan = strategy.replan(env, policy, obs, ep_seed, r, job.K, job.h, scorer)
        for key, v in plan.times.items():
            times[key] += v
        t1 = time.perf_counter()
        if plan.end_state is not None:  # commit the chosen branch: exact restore of its end state
            snap, obs = plan.end_state
            env.restore(snap, render=False)
            success = bool(obs["success"])
            times["sim_s"] += time.perf_counter() - t1
        else:
            obs, _, success, _ = env.run_prefix(plan.prefix)
            times["sim_s"] += time.perf_counter() - t1
            if not success and env.t < env.max_steps:
                t2 = time.perf_counter()
                obs["images"] = env.render()
                times["render_s"] += time.perf_counter() - t2
        replans.append({"family": job.family, "server": job.server, "task": job.task,
                        "episode_index": episode_index, "strategy": job.strategy, "replan": r, "t": t_before,
                        "chosen": plan.chosen, "n_success": plan.n_success, "scores": plan.scores,
                        "rewards": plan.rewards})
        r += 1
        if r % 10 == 0:
            log.info("  episode %d: replan %d, t=%d, last choice %d (%d successful candidates)", episode_index, r,
                     env.t, plan.chosen, plan.n_success)
    record = {"family": job.family, "server": job.server, "server_seed": job.server_seed, "suite": job.suite,
              "task": job.task, "episode_index": episode_index, "episode_seed": ep_seed, "init_index": init_index,
              "strategy": job.strategy, "K": job.K, "h": job.h,
              "temperature": float(job.policy_options.get("temperature", float("nan"))), "success": success,
              "steps": env.t, "replans": r, "wall_s": time.perf_counter() - t0, **times}
    return record, replans


def run_online_job(job: OnlineJob, episodes_out: str, replans_out: str) -> dict[str, Any]:
    """Run (or resume) a job's episodes; each finished episode is journaled before the next starts."""
    from ..sim import check_backend, make_env, select_backend
    from .scorer import ProbeScorer

    strategy = make_strategy(job.strategy)
    policy = make_policy(job.policy, job.task, **job.policy_options)
    select_backend(job.render_backend)
    check_backend(job.render_backend)
    fp = job.fingerprint()
    ep_journal, rp_journal = EpisodeJournal(episodes_out, fp), EpisodeJournal(replans_out, fp)
    done = ep_journal.done() & rp_journal.done()  # an episode counts once both of its tables are journaled
    todo = [i for i in range(job.episodes) if i not in done]
    if len(todo) < job.episodes:
        log.info("resuming: %d of %d episodes already journaled", job.episodes - len(todo), job.episodes)
    env = make_env(job.suite, job.task, job.cameras, job.height, job.width, job.max_steps, job.settle_steps)
    scorer = None
    if strategy.needs_probe:
        p = job.probe
        scorer = ProbeScorer(p["backbone"], p["layer"], p["path"], job.suite, job.task, env.instruction,
                             camera=job.cameras[0], threads=job.threads)
    wins = 0
    for n, i in enumerate(todo, 1):
        record, replans = run_online_episode(env, policy, strategy, job, i, scorer)
        rp_journal.write(i, pa.Table.from_pylist(replans, schema=REPLAN_SCHEMA))
        ep_journal.write(i, pa.Table.from_pylist([record], schema=EPISODE_SCHEMA))
        wins += record["success"]
        log.info("%s/%s/%s/%s episode %d (%d/%d): success=%s steps=%d in %.1f s; successes so far %d/%d",
                 job.family, job.server, job.task, job.strategy, i, n, len(todo), record["success"],
                 record["steps"], record["wall_s"], wins, n)
    env.close()
    rp_journal.finalize(REPLAN_SCHEMA)
    rows = ep_journal.finalize(EPISODE_SCHEMA)
    return {"episodes": rows}

