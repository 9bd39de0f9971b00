"""The prepared GPU check of the VLA paths, on tiny checkpoints built locally (one script, a few minutes):

1. a tiny random Pi0.5 (the real LeRobot code) loads on ``--device``; ``sample_chunks`` of K=16 candidates in
   one batched call against 16 single calls with the same noises: equal chunks, and the time of each;
2. the prefix features (``vlm_final``) of 16 observations in one batch;
3. value-guided replans at K=16 on LIBERO with that policy and a probe on its own ``vlm_final`` layer as
   the scorer, at 1 and at ``--branch-workers`` simulator workers (the same choices either way; the time of
   the second replan, the steady state).

Prints one JSON object. On a machine without a GPU, ``--device cpu`` runs the same code (the numbers then
say nothing about the GPU). Run it in the `vla` environment from the repository root:

    MUJOCO_GL=egl python tools/vla_gpu_check.py --device cuda --branch-workers 8
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TASK = "put_the_wine_bottle_on_the_rack"


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        import torch

        torch.cuda.synchronize()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--K", type=int, default=16)
    ap.add_argument("--branch-workers", type=int, default=8)
    args = ap.parse_args()
    from vlaprobe import seeds
    from vlaprobe.backbones import make_backbone
    from vlaprobe.online.branches import BranchPool
    from vlaprobe.online.job import OnlineJob
    from vlaprobe.online.scorer import ProbeScorer, observation_frames
    from vlaprobe.online.strategies import ValueGuided
    from vlaprobe.policies import EpisodeContext, make_policy
    from vlaprobe.probes import RidgeProbe
    from vlaprobe.sim import make_env, select_backend
    from vlaprobe.vla.tiny import build_tiny_pi05, tiny_pi05_arch

    select_backend("egl")
    out: dict = {"device": args.device, "K": args.K}
    with tempfile.TemporaryDirectory() as tmp, tiny_pi05_arch():
        ckpt = build_tiny_pi05(Path(tmp) / "tiny_pi05", cameras=1)
        opts = {"model": str(ckpt), "device": args.device}
        policy = make_policy("pi05", TASK, **opts)
        env = make_env("libero_goal", TASK, ("agentview",), 64, 64, max_steps=300, settle_steps=2)
        obs = env.reset(0, 3)
        policy.reset(EpisodeContext("libero_goal", TASK, env.instruction, 0, 3, env))
        rngs = lambda: [seeds.generator(seeds.candidate_seed(3, 0, k)) for k in range(args.K)]  # noqa: E731
        policy.sample_chunks(obs, rngs())  # warm: load, compile kernels
        _sync(args.device)
        t0 = time.perf_counter()
        batched = policy.sample_chunks(obs, rngs())
        _sync(args.device)
        t1 = time.perf_counter()
        single = np.stack([policy.sample_chunk(obs, rng) for rng in rngs()])
        _sync(args.device)
        t2 = time.perf_counter()
        out["sample_chunks_K_s"] = round(t1 - t0, 4)
        out["sample_chunk_x_K_s"] = round(t2 - t1, 4)
        out["batched_speedup"] = round((t2 - t1) / (t1 - t0), 2)
        out["batched_equals_single_max_abs"] = float(np.abs(batched - single).max())

        entry = {
            "name": "pi05",
            "kind": "pi05",
            "model": str(ckpt),
            "device": args.device,
            "layers": ["vlm_final"],
            "cameras": ["agentview"],
        }
        bb = make_backbone(entry)
        obs["images"] = env.render()
        frames = observation_frames(
            bb.columns,
            [obs] * args.K,
            "agentview",
            {"instruction": env.instruction, "suite": "libero_goal", "task": TASK},
        )
        bb.extract(frames)  # warm
        _sync(args.device)
        t0 = time.perf_counter()
        f = bb.extract(frames)["vlm_final"]
        _sync(args.device)
        out["features_batch_K_s"] = round(time.perf_counter() - t0, 4)
        rng = np.random.default_rng(0)  # a probe on the layer's real width (its values do not matter here)
        X = np.vstack([f, f + rng.standard_normal(f.shape).astype(np.float32)])
        probe = RidgeProbe(cv=2).fit(X, rng.random(len(X)), np.arange(len(X)) % 4)
        probe_dir = Path(tmp) / "probe"
        probe_dir.mkdir()
        np.savez(probe_dir / "probe.npz", **probe.state())
        scorer = ProbeScorer(
            entry,
            "vlm_final",
            str(probe_dir / "probe.npz"),
            "libero_goal",
            TASK,
            env.instruction,
            camera="agentview",
        )
        job = OnlineJob(
            family="f",
            server="s1",
            server_seed=1111,
            suite="libero_goal",
            task=TASK,
            strategy="value",
            episodes=1,
            K=args.K,
            h=5,
            policy="pi05",
            policy_options=opts,
            height=64,
            width=64,
            settle_steps=2,
            probe={"backbone": entry, "layer": "vlm_final", "path": str(probe_dir / "probe.npz")},
        )
        for workers in sorted({1, args.branch_workers}):
            obs = env.reset(0, 3)
            policy.reset(EpisodeContext("libero_goal", TASK, env.instruction, 0, 3, env))
            with BranchPool(job, workers) as pool:
                chosen = []
                for r in range(
                    2
                ):  # the second replan is the steady state (the first starts the workers' episode)
                    t0 = time.perf_counter()
                    plan = ValueGuided().replan(env, policy, obs, 3, r, args.K, 5, scorer, pool)
                    _sync(args.device)
                    wall = time.perf_counter() - t0
                    snap, obs = plan.end_state
                    env.restore(snap, render=False)
                    chosen.append(plan.chosen)
                out[f"value_replan_s_workers{workers}"] = round(wall, 3)
                out[f"value_replan_times_workers{workers}"] = {k: round(v, 4) for k, v in plan.times.items()}
                out[f"value_replan_chosen_workers{workers}"] = chosen
        env.close()
    chosen = [v for k, v in out.items() if k.startswith("value_replan_chosen_")]
    out["ok"] = bool(out["batched_equals_single_max_abs"] < 1e-4 and all(c == chosen[0] for c in chosen))
    print(json.dumps(out, indent=1))
    if not out["ok"]:
        raise SystemExit(
            "GPU check failed: batched and single sampling, or serial and parallel branches, differ"
        )


if __name__ == "__main__":
    main()
