"""The learned policy end to end on this machine, each stage timed: expert demonstrations (rollout shards of
the scripted experts at a low temperature), their EfficientNet-Lite0 features, flow-matching training (time
and peak memory), and the greedy screening of the trained policy on every task (Wilson intervals).

    MUJOCO_GL=egl python tools/learned_policy.py --out /tmp/learned --demos 20 --states 20

Stages whose outputs exist are reused (delete a stage's folder to redo it). Prints one JSON summary.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import resource
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

SIM = dict(
    cameras=("agentview",), height=128, width=128, render_quality="fast", max_steps=300, settle_steps=10
)


def _rollout(args: tuple) -> tuple[str, float]:
    """One rollout shard (a process of the pool): demonstrations or a screening block."""
    from vlaprobe.rollouts import RolloutJob, run_rollout_shard

    task, block, episodes, seed, policy, options, mode, out = args
    t0 = time.perf_counter()
    if not Path(out).exists():
        job = RolloutJob(
            suite="libero_goal",
            task=task,
            policy=policy,
            policy_options=options,
            block=block,
            episodes_per_block=episodes,
            seed=seed,
            mode=mode,
            **SIM,
        )
        run_rollout_shard(job, out, threads=1)
    return out, time.perf_counter() - t0


def _features(args: tuple) -> tuple[str, float]:
    from vlaprobe.features import run_feature_shard

    shard, out = args
    t0 = time.perf_counter()
    if not Path(out).exists():
        run_feature_shard(
            {"name": "efficientnet_lite0", "kind": "efficientnet_lite0", "layers": ["head"]},
            shard,
            {"head": out},
            batch_size=64,
            threads=1,
        )
    return out, time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--demos", type=int, default=20, help="demonstration episodes per task (2 blocks)")
    ap.add_argument("--demo-temperature", type=float, default=0.3)
    ap.add_argument("--states", type=int, default=20, help="greedy screening episodes per task")
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tasks", nargs="*")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")

    from vlaprobe.learned import (
        LearnedPolicyConfig,
        ObservationEncoder,
        describe,
        load_demonstrations,
        train_policy,
    )
    from vlaprobe.sim import list_tasks

    out = Path(args.out)
    for sub in ("demos", "features", "screen"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    tasks = args.tasks or list_tasks("libero_goal")
    summary: dict = {
        "demo_temperature": args.demo_temperature,
        "demos_per_task": args.demos,
        "states": args.states,
    }
    half = max(1, args.demos // 2)
    jobs = [
        (
            t,
            b,
            half,
            7,
            "scripted_expert",
            {"temperature": args.demo_temperature},
            "sample",
            str(out / "demos" / f"{t}.block{b}.parquet"),
        )
        for t in tasks
        for b in (0, 1)
    ]
    # spawned, never forked: a fork after this process ran torch (training) deadlocks in OpenMP
    spawn = multiprocessing.get_context("spawn")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        shards = [p for p, _ in pool.map(_rollout, jobs)]
    summary["demos_wall_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        feats = [
            p for p, _ in pool.map(_features, [(s, str(out / "features" / Path(s).name)) for s in shards])
        ]
    summary["features_wall_s"] = time.perf_counter() - t0

    ckpt = out / "policy.pt"
    if not ckpt.exists():
        t0 = time.perf_counter()
        demos = load_demonstrations(shards, {"head": feats}, 10, ObservationEncoder(("head",)))
        summary["load_s"] = time.perf_counter() - t0
        model = train_policy(
            demos, LearnedPolicyConfig(epochs=args.epochs), threads=args.workers, log_every=5
        )
        model.save(ckpt)
        summary["train"] = {k: v for k, v in describe(model).items() if k != "data"} | {
            "data": {k: v for k, v in model.metadata["data"].items() if k != "episode_ids"}
        }
        summary["train_peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    screen = [
        (
            t,
            0,
            args.states,
            12345,
            "learned",
            {"checkpoint": str(ckpt)},
            "greedy",
            str(out / "screen" / f"{t}.parquet"),
        )
        for t in tasks
    ]
    with ProcessPoolExecutor(args.workers, mp_context=spawn) as pool:
        done = list(pool.map(_rollout, screen))
    summary["screen_wall_s"] = time.perf_counter() - t0

    import polars as pl
    from statsmodels.stats.proportion import proportion_confint

    rows = []
    for (task, *_), (path, wall) in zip(screen, done):
        eps = pl.read_parquet(path, columns=["episode_id", "success", "T"]).unique("episode_id")
        k, n = int(eps["success"].sum()), eps.height
        lo, hi = proportion_confint(k, n, method="wilson")
        rows.append(
            {
                "task": task,
                "successes": k,
                "episodes": n,
                "rate": k / n,
                "wilson_lo": lo,
                "wilson_hi": hi,
                "mean_T": float(eps["T"].mean()),
                "wall_s": wall,
            }
        )
    summary["screening"] = rows
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
