"""Rollout job throughput against the floor of raw LIBERO ``env.step`` + render, side by side in one run.

The job is the real ``run_rollout_shard`` (policy, episode loop, PNG encoding, journal and Parquet
writing). Two floors replay exactly the job's episodes on a bare LIBERO ``OffScreenRenderEnv`` (same seeds
and initial states, same settle steps, the recorded actions):

* ``robosuite_obs``: robosuite's own camera observable at the same camera and size (the usual way);
* ``step_render``: robosuite observables disabled, one ``sim.render`` of the camera per step: the
  tightest floor, simulator and renderer only.

All exclude building the env and include the resets.

    python benchmarks/rollout_throughput.py [--task put_the_bowl_on_the_stove] [--episodes 3] [--size 128]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import polars as pl
from harness import report

from vlaprobe import seeds
from vlaprobe.rollouts import RolloutJob, run_rollout_shard
from vlaprobe.sim import NOOP_ACTION, get_task, init_states

REFERENCE = "raw LIBERO `env.step` and render replaying the same episodes"


def floor_seconds(job: RolloutJob, episodes: pl.DataFrame, kind: str) -> tuple[float, int]:
    from libero.libero.envs.env_wrapper import OffScreenRenderEnv

    spec = get_task(job.suite, job.task)
    env = OffScreenRenderEnv(
        bddl_file_name=spec.bddl_file,
        camera_names=list(job.cameras),
        camera_heights=job.height,
        camera_widths=job.width,
        ignore_done=True,
        use_camera_obs=kind == "robosuite_obs",
    )
    if kind == "step_render":
        for observable in env.env._observables.values():
            observable.set_enabled(False)
    states = init_states(job.suite, job.task)
    frames = 0
    t0 = time.perf_counter()
    for ep in episodes.partition_by("episode_id", maintain_order=True):
        env.seed(seeds.env_seed(int(ep["episode_seed"][0])))
        env.reset()
        env.set_init_state(states[int(ep["init_index"][0])])
        for _ in range(job.settle_steps):
            env.step(NOOP_ACTION)
        for action in ep.sort("t")["action"].to_list():
            obs, _, _, _ = env.step(np.asarray(action, dtype=np.float64))
            if kind == "step_render":
                env.sim.render(camera_name=job.cameras[0], width=job.width, height=job.height)
            else:
                assert f"{job.cameras[0]}_image" in obs
            frames += 1
    dt = time.perf_counter() - t0
    env.close()
    return dt, frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="put_the_bowl_on_the_stove")
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--out", default=None, help="write the result as JSON here")
    args = ap.parse_args()
    job = RolloutJob(
        suite="libero_goal",
        task=args.task,
        block=0,
        episodes_per_block=args.episodes,
        height=args.size,
        width=args.size,
    )
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "shard.parquet"
        summary = run_rollout_shard(job, str(out))
        episodes = pl.read_parquet(out, columns=["episode_id", "episode_seed", "init_index", "t", "action"])
    job_s = summary["wall_s"] - summary["build_s"]
    frames = summary["frames"]
    result = {
        "task": args.task,
        "episodes": args.episodes,
        "size": args.size,
        "frames": frames,
        "job_fps": frames / job_s,
    }
    for kind in ("robosuite_obs", "step_render"):
        floor_s, n = floor_seconds(job, episodes, kind)
        assert n == frames
        result[f"{kind}_fps"] = n / floor_s
        result[f"job_over_{kind}_time"] = job_s / floor_s
    report(
        __file__,
        result,
        f"a rollout job {result['job_fps']:.1f} frames/s against raw step + render {result['step_render_fps']:.1f} "
        f"({result['job_over_step_render_time']:.2f}x the floor's time)",
    )
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
