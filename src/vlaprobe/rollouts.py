"""Rollout shards: episodes of a policy on one LIBERO task, written as a Parquet frame table.

One shard is one (suite, task, block) job: episodes ``block * episodes_per_block + i``. Each episode's seed
comes from (rollout seed, suite/task, episode index), its initial state is official state
``episode_index % n_init_states``, and every chunk is drawn from a generator of (episode seed, chunk index),
so a shard is reproducible bit for bit apart from its timing columns.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa

from . import __version__, seeds, targets
from .episodes import EpisodeJob, JobJournals, start_episode
from .policies import Policy, chunk_prefix
from .runtime import limit_torch_threads
from .storage.contracts import rollout_schema
from .storage.frames import IMAGE_CONVENTION, encode_png
from .storage.identity import identity_metadata

if TYPE_CHECKING:
    import polars as pl

log = logging.getLogger(__name__)

ROLLOUT_MODES = ("sample", "greedy")  # every chunk from the rollout stream, or the policy's greedy decode


@dataclass(frozen=True, kw_only=True)
class RolloutJob(EpisodeJob):
    """Everything that determines one rollout shard (and nothing volatile, so it can be a rerun trigger)."""

    block: int
    episodes_per_block: int
    seed: int = 0
    gamma: float = 0.99
    replan_every: int = 5
    mode: str = "sample"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.block < 0 or self.episodes_per_block < 1:
            raise ValueError(
                f"need block >= 0 and episodes_per_block >= 1, got {self.block}, {self.episodes_per_block}"
            )
        if self.mode not in ROLLOUT_MODES:
            raise ValueError(f"mode must be 'sample' or 'greedy', got {self.mode!r}")
        if not self.cameras:
            raise ValueError("a rollout needs at least one camera (the 'image' column)")
        if self.replan_every < 1:
            raise ValueError(f"replan_every must be >= 1, got {self.replan_every}")

    @property
    def episode_indices(self) -> range:
        start = self.block * self.episodes_per_block
        return range(start, start + self.episodes_per_block)


def episode_id(suite: str, task: str, episode_index: int) -> str:
    return f"{suite}/{task}/{episode_index:06d}"


@dataclass
class Episode:
    """One finished episode: per-frame columns and the outcome."""

    index: int
    init_index: int
    seed: int
    success: bool
    T: int  # frames (steps taken), whether or not they were recorded
    frames: dict[str, list] = field(repr=False)


def run_episode(
    env,
    policy: Policy,
    *,
    suite: str,
    task: str,
    base_seed: int,
    episode_index: int,
    replan_every: int,
    mode: str,
    record: bool = True,
) -> Episode:
    """Run episode ``episode_index`` of (``base_seed``, suite/task) to success or the cap, executing the first
    ``replan_every`` actions of each chunk."""
    obs, ep_seed, init_index = start_episode(env, policy, suite, task, base_seed, episode_index)
    cams = env.cameras
    frames: dict[str, list] = {
        k: []
        for k in (
            "action",
            "reward",
            "proprio",
            "object_state",
            "sim_state",
            "step_s",
            "render_s",
            *(f"img:{c}" for c in cams),
        )
    }
    queue: list[np.ndarray] = []
    chunk_index = 0
    render_s = env.last_render_s  # the render of the current frame's images
    success = bool(obs["success"])
    while not success and env.t < env.max_steps:
        if not queue:
            if mode == "greedy":
                chunk = policy.greedy_chunk(obs)
            else:
                chunk = policy.sample_chunk(
                    obs, seeds.generator(ep_seed, seeds.STREAM_ROLLOUT_CHUNK, chunk_index)
                )
            queue = list(chunk_prefix(chunk, replan_every))
            chunk_index += 1
        action = queue.pop(0)
        if record:
            frames["proprio"].append(obs["proprio"])
            frames["object_state"].append(obs["object_state"])
            frames["sim_state"].append(env.sim_state())
            for c in cams:
                frames[f"img:{c}"].append(encode_png(obs["images"][c]))
            frames["render_s"].append(render_s)
        obs, reward, success, info = env.step(action, render=False)
        if not success and env.t < env.max_steps:  # the final observation is never a frame: skip its render
            t0 = time.perf_counter()
            obs["images"] = env.render()
            render_s = time.perf_counter() - t0
        if record:
            frames["action"].append(action)
            frames["reward"].append(reward)
            frames["step_s"].append(info["step_s"])
    return Episode(episode_index, init_index, ep_seed, bool(success), env.t, frames)


def episode_table(ep: Episode, job: RolloutJob, instruction: str, schema: pa.Schema) -> pa.Table:
    """The frame rows of one episode in the rollout contract."""
    T = ep.T
    f = ep.frames
    cols: dict[str, Any] = {
        "episode_id": [episode_id(job.suite, job.task, ep.index)] * T,
        "suite": [job.suite] * T,
        "task": [job.task] * T,
        "instruction": [instruction] * T,
        "init_index": np.full(T, ep.init_index, np.int32),
        "episode_seed": np.full(T, ep.seed, np.int64),
        "policy": [job.policy] * T,
        **targets.episode_labels(T, ep.success, job.gamma),  # t, T, success, value_mc, progress, time_to_go
        "action": [np.asarray(a, np.float32) for a in f["action"]],
        "reward": np.asarray(f["reward"], np.float32),
        "proprio": f["proprio"],
        "object_state": f["object_state"],
        "sim_state": f["sim_state"],
        "image": f[f"img:{job.cameras[0]}"],
        **{f"image_{c}": f[f"img:{c}"] for c in job.cameras[1:]},
        "episode_index": np.full(T, ep.index, np.int32),
        "block": np.full(T, job.block, np.int32),
        "step_s": np.asarray(f["step_s"], np.float64),
        "render_s": np.asarray(f["render_s"], np.float64),
    }
    return pa.table({k: pa.array(cols[k], type=schema.field(k).type) for k in schema.names}, schema=schema)


def shard_identity(job: RolloutJob) -> dict[str, Any]:
    """What a rollout shard is (its ``vlaprobe.identity`` record): suite, task, block, its episode ids, the
    discount of its value_mc and the hash of the settings that made it."""
    return {
        "artifact": "rollout_shard",
        "suite": job.suite,
        "task": job.task,
        "block": job.block,
        "episode_ids": [episode_id(job.suite, job.task, i) for i in job.episode_indices],
        "gamma": job.gamma,
        "config_sha": job.config_sha(),
    }


def shard_metadata(job: RolloutJob, env) -> dict[str, str]:
    return {
        **identity_metadata(shard_identity(job)),
        "vlaprobe.version": __version__,
        "vlaprobe.gamma": repr(job.gamma),
        "vlaprobe.job": json.dumps(dataclasses.asdict(job), sort_keys=True, default=list),
        "vlaprobe.cameras": json.dumps(list(job.cameras)),
        "vlaprobe.image_convention": IMAGE_CONVENTION,
        "vlaprobe.proprio": "eef_pos(3), eef_axis_angle(3), gripper_qpos(2), arm_joint_pos(7)",
        "vlaprobe.object_state": json.dumps(env.object_state_names),
        "vlaprobe.sim_state": "mjSTATE_FULLPHYSICS (time, qpos, qvel, act, plugin)",
    }


def run_rollout_shard(job: RolloutJob, output: str, threads: int | None = None) -> dict[str, Any]:
    """Run (or resume) one shard and write it to ``output``; returns a summary. Progress goes to the log.
    ``threads``: the job's share of the machine, which bounds torch's threads for a policy that runs torch
    (None: the process's setting stays)."""
    from .sim import get_task

    if threads is not None:
        limit_torch_threads(threads)
    spec = get_task(job.suite, job.task)  # unknown names fail here, before any simulation
    policy = job.make_policy()
    job.prepare_backend()
    with JobJournals(job, {"frames": output}) as journals:  # locks released however the job ends
        todo = journals.todo(job.episode_indices)
        t0 = time.perf_counter()
        env = job.make_env()
        build_s = time.perf_counter() - t0
        log.info(
            "built env for %s/%s in %.1f s (%d initial states)",
            job.suite,
            job.task,
            build_s,
            env.n_init_states,
        )
        schema = rollout_schema(job.cameras[1:]).with_metadata(shard_metadata(job, env))
        wins = 0
        for n, index in enumerate(todo, 1):
            t1 = time.perf_counter()
            ep = run_episode(
                env,
                policy,
                suite=job.suite,
                task=job.task,
                base_seed=job.seed,
                episode_index=index,
                replan_every=job.replan_every,
                mode=job.mode,
            )
            journals.write(index, {"frames": episode_table(ep, job, spec.instruction, schema)})
            wins += ep.success
            dt = time.perf_counter() - t1
            log.info(
                "episode %d/%d (index %d, init %d): success=%s T=%d in %.1f s (%.1f frames/s); "
                "successes so far %d/%d",
                n,
                len(todo),
                index,
                ep.init_index,
                ep.success,
                ep.T,
                dt,
                ep.T / dt,
                wins,
                n,
            )
        env.close()
        rows = journals.finalize({"frames": schema})["frames"]
    wall_s = time.perf_counter() - t0
    log.info("wrote %s: %d frames, %d episodes in %.1f s", output, rows, job.episodes_per_block, wall_s)
    return {
        "output": output,
        "frames": rows,
        "episodes": job.episodes_per_block,
        "build_s": build_s,
        "wall_s": wall_s,
    }


def summarize_shards(paths: list[str], output: str) -> pl.DataFrame:
    """Per-task episodes, successes, success rate and mean length over rollout shards, written as CSV."""
    import polars as pl

    from .storage.contracts import check_rollout_table, check_unique_episodes, rollout_identity

    frames, identities = [], {}
    for p in paths:
        table = check_rollout_table(p)
        identities[p] = rollout_identity(table, p)
        frames.append(pl.from_arrow(table.select(["suite", "task", "episode_id", "success", "T"])))
    check_unique_episodes(identities)
    episodes = pl.concat(frames).unique(subset="episode_id", keep="first")
    table = (
        episodes.group_by("suite", "task")
        .agg(
            pl.len().alias("episodes"),
            pl.col("success").sum().alias("successes"),
            pl.col("success").mean().alias("success_rate"),
            pl.col("T").mean().alias("mean_T"),
            pl.col("T").filter(pl.col("success")).mean().alias("mean_T_success"),
            pl.col("T").sum().alias("frames"),
        )
        .sort("suite", "task")
    )
    table.write_csv(output)
    log.info("rollout summary:\n%s", table)
    return table
