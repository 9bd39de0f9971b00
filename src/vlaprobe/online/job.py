"""Online selection jobs: one (family, server, task, strategy) runs its episodes with durable journaling.

Episode ``i`` of a server has its seed from (server seed, suite/task, i) and official initial state
``i % n_init``, so every strategy of a paired unit (family, server, task, episode index) starts from the
same state with the same seed, and random and value-guided runs see the same candidate sets.
"""

from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import pyarrow as pa

from ..episodes import EpisodeJob, JobJournals, start_episode
from ..storage.identity import identity_metadata
from .branches import BranchPool
from .strategies import make_strategy

log = logging.getLogger(__name__)

TIME_KEYS = ("policy_s", "sim_s", "render_s", "features_s", "scoring_s")

EPISODE_SCHEMA = pa.schema(
    [
        ("family", pa.string()),
        ("server", pa.string()),
        ("server_seed", pa.int64()),
        ("suite", pa.string()),
        ("task", pa.string()),
        ("episode_index", pa.int32()),
        ("episode_seed", pa.int64()),
        ("init_index", pa.int32()),
        ("strategy", pa.string()),
        ("K", pa.int32()),
        ("h", pa.int32()),
        ("temperature", pa.float64()),
        ("success", pa.bool_()),
        ("steps", pa.int32()),
        ("replans", pa.int32()),
        ("wall_s", pa.float64()),
        *((k, pa.float64()) for k in TIME_KEYS),
        ("render_quality", pa.string()),
        ("observation_timing", pa.string()),
        ("config_sha", pa.string()),
        ("probe_sha", pa.string()),
    ]
)
REPLAN_SCHEMA = pa.schema(
    [
        ("family", pa.string()),
        ("server", pa.string()),
        ("task", pa.string()),
        ("episode_index", pa.int32()),
        ("strategy", pa.string()),
        ("replan", pa.int32()),
        ("t", pa.int32()),
        ("chosen", pa.int32()),
        ("n_success", pa.int32()),
        ("scores", pa.list_(pa.float64())),
        ("rewards", pa.list_(pa.float64())),
    ]
)


@dataclass(frozen=True, kw_only=True)
class OnlineJob(EpisodeJob):
    """Everything that determines one online job's episodes (a rerun trigger; ``threads`` changes none)."""

    family: str
    server: str
    server_seed: int
    strategy: str
    episodes: int
    K: int = 16
    h: int = 5
    probe: dict[str, Any] | None = (
        None  # {backbone: entry, layer, path[, embeddings]} for strategies that score
    )
    threads: int = 1
    branch_workers: int = 1  # processes for a replan's simulator branches (results do not depend on it)

    volatile: ClassVar[tuple[str, ...]] = ("threads", "branch_workers")

    def __post_init__(self) -> None:
        super().__post_init__()
        strategy = make_strategy(self.strategy)
        if self.K < 1 or self.h < 1 or self.episodes < 1 or self.branch_workers < 1:
            raise ValueError(
                f"need K, h, episodes, branch_workers >= 1; got {self.K}, {self.h}, {self.episodes}, "
                f"{self.branch_workers}"
            )
        if strategy.needs_probe and not self.probe:
            raise ValueError(f"strategy {self.strategy!r} needs a probe (online.probe / probes.primary)")


def job_scorer(job: OnlineJob, env=None):
    """The probe scorer of a job whose strategy scores candidates (None for the others); built before any env,
    so that a probe that is not the job's fails before any simulation."""
    from ..sim import get_task
    from .scorer import ProbeScorer

    if not make_strategy(job.strategy).needs_probe:
        return None
    p = job.probe
    return ProbeScorer(
        p["backbone"],
        p["layer"],
        p["path"],
        job.suite,
        job.task,
        get_task(job.suite, job.task).instruction,
        camera=job.cameras[0],
        threads=job.threads,
        embeddings=p.get("embeddings"),
    )


def job_metadata(job: OnlineJob, scorer=None, design: dict | None = None) -> dict[str, str]:
    """An online episode table's identity record: the job's unit keys, the hash of its settings, the hash of
    the family's declared design it ran under (None: none declared) and, for a strategy that scores, the
    identity of the probe that scored (``ProbeScorer.identity``)."""
    record = {
        "artifact": "online_episodes",
        "family": job.family,
        "server": job.server,
        "task": job.task,
        "strategy": job.strategy,
        "config_sha": job.config_sha(),
        "probe": scorer.identity if scorer is not None else None,
        "design": design,
        "design_sha": (design or {}).get("design_sha"),
    }
    return identity_metadata(record)


def run_online_episode(
    env,
    policy,
    strategy,
    job: OnlineJob,
    episode_index: int,
    scorer=None,
    branches=None,
    capture=None,
    last_replan: int | None = None,
):
    """One episode under ``strategy``: returns its record (the online-episode contract) and replan rows.
    ``branches`` (a ``BranchPool``) runs a branching strategy's simulator branches; serial where None.
    ``capture(r, t, plan)`` sees every replan's ``Replan`` (its candidates' end observations included).
    ``last_replan`` stops after that replan: its rows are the episode's first ones, its record is no episode's."""
    t0 = time.perf_counter()
    reads_images = getattr(policy, "reads_images", True)  # else no observation between replans is rendered
    obs, ep_seed, init_index = start_episode(env, policy, job.suite, job.task, job.server_seed, episode_index)
    times = dict.fromkeys(TIME_KEYS, 0.0)
    replans: list[dict[str, Any]] = []
    success, r = bool(obs["success"]), 0
    while not success and env.t < env.max_steps:
        t_before = env.t
        plan = strategy.replan(env, policy, obs, ep_seed, r, job.K, job.h, scorer, branches)
        if capture is not None:
            capture(r, t_before, plan)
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
            if not success and env.t < env.max_steps and reads_images:
                t2 = time.perf_counter()
                obs["images"] = env.render()
                times["render_s"] += time.perf_counter() - t2
        replans.append(
            {
                "family": job.family,
                "server": job.server,
                "task": job.task,
                "episode_index": episode_index,
                "strategy": job.strategy,
                "replan": r,
                "t": t_before,
                "chosen": plan.chosen,
                "n_success": plan.n_success,
                "scores": plan.scores,
                "rewards": plan.rewards,
            }
        )
        r += 1
        if last_replan is not None and r > last_replan:
            break
        if r % 10 == 0:
            log.info(
                "  episode %d: replan %d, t=%d, last choice %d (%d successful candidates)",
                episode_index,
                r,
                env.t,
                plan.chosen,
                plan.n_success,
            )
    record = {
        "family": job.family,
        "server": job.server,
        "server_seed": job.server_seed,
        "suite": job.suite,
        "task": job.task,
        "episode_index": episode_index,
        "episode_seed": ep_seed,
        "init_index": init_index,
        "strategy": job.strategy,
        "K": job.K,
        "h": job.h,
        "temperature": float(job.policy_options.get("temperature", float("nan"))),
        "success": success,
        "steps": env.t,
        "replans": r,
        "wall_s": time.perf_counter() - t0,
        **times,
        "render_quality": job.render_quality,
        "observation_timing": job.observation_timing,
        "config_sha": job.config_sha(),
        "probe_sha": scorer.identity["sha"] if scorer is not None else None,
    }
    return record, replans


def run_online_job(
    job: OnlineJob, episodes_out: str, replans_out: str, design: str | None = None
) -> dict[str, Any]:
    """Run (or resume) a job's episodes; each finished episode is journaled before the next starts.
    ``design``: the family's declared design file (``online.design``), whose hash the episodes record."""
    strategy = make_strategy(job.strategy)
    policy = job.make_policy()
    scorer = job_scorer(job)
    job.prepare_backend()
    record = None
    if design:
        from .design import read_design

        record = read_design(design)
        if record.get("family") != job.family:
            raise ValueError(
                f"{design}: the declared design of family {record.get('family')!r}, not {job.family!r}"
            )
    meta = job_metadata(job, scorer, record)
    schemas = {"replans": REPLAN_SCHEMA.with_metadata(meta), "episodes": EPISODE_SCHEMA.with_metadata(meta)}
    with (
        JobJournals(job, {"replans": replans_out, "episodes": episodes_out}) as journals,
        contextlib.ExitStack() as stack,
    ):
        todo = journals.todo(range(job.episodes))
        workers = min(job.branch_workers, job.K) if strategy.branches and todo else 1  # no idle workers
        branches = stack.enter_context(BranchPool(job, workers))
        # physics only where nothing looks: no branch end to score and a policy that reads no images (the
        # scripted expert's greedy and random jobs), so no render context and no frame rendered
        sees = strategy.branches or getattr(policy, "reads_images", True)
        env = job.make_env() if sees else job.make_env(cameras=())
        wins = 0
        for n, i in enumerate(todo, 1):
            record, replans = run_online_episode(env, policy, strategy, job, i, scorer, branches)
            journals.write(
                i,
                {
                    "replans": pa.Table.from_pylist(replans, schema=schemas["replans"]),
                    "episodes": pa.Table.from_pylist([record], schema=schemas["episodes"]),
                },
            )
            wins += record["success"]
            log.info(
                "%s/%s/%s/%s episode %d (%d/%d): success=%s steps=%d in %.1f s; successes so far %d/%d",
                job.family,
                job.server,
                job.task,
                job.strategy,
                i,
                n,
                len(todo),
                record["success"],
                record["steps"],
                record["wall_s"],
                wins,
                n,
            )
        env.close()
        rows = journals.finalize(schemas)
    return {"episodes": rows["episodes"]}
