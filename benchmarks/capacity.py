"""A capacity model from measured per-component costs: the default run on this machine, and the paper config's
online stage on one GPU node and on a SLURM cluster of N such nodes.

Measured here, in one run (one process, this machine): a physics step of a LIBERO-Goal scene, a render per
quality and size, the CPU stand-in's candidate sampling per K, EfficientNet-Lite0 features per batch, a ridge
probe fit on one layer's default-run shape. With ``--run DIR`` (a finished default run), the stage sums of its
Snakemake benchmark files too, beside the wall time it took (``--wall-min``).

GPU costs (a Pi0.5 K-candidate sample and its prefix features on the GPU) cannot be measured on this machine:
they are parameters (``--gpu-sample-s``, ``--gpu-features-s``), printed as assumptions, until the GPU check
of issue 18 measures them.

    python benchmarks/capacity.py --run /path/to/run --wall-min 48 [--nodes 1 4 16]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from harness import report

REFERENCE = "the measured default run's wall time (--wall-min) for the model's own prediction"


def measure_sim() -> dict:
    from vlaprobe.sim import RENDER_QUALITIES, make_env, select_backend

    select_backend("egl")
    task = "push_the_plate_to_the_front_of_the_stove"
    out: dict = {"render_ms": {}}
    for size, cams in ((128, ("agentview",)), (256, ("agentview", "robot0_eye_in_hand"))):
        for q in RENDER_QUALITIES:
            env = make_env("libero_goal", task, cams, size, size, render_quality=q)
            env.reset(0, 0)
            env.render()
            t0 = time.perf_counter()
            for _ in range(10):
                env.render()
            out["render_ms"][f"{q}/{size}px/{len(cams)}cam"] = round((time.perf_counter() - t0) / 10 * 1e3, 1)
            if size == 128 and q == "libero":
                rng = np.random.default_rng(0)
                t0 = time.perf_counter()
                for _ in range(100):
                    env.step(np.append(rng.uniform(-0.3, 0.3, 6), -1.0), render=False)
                out["step_ms"] = round((time.perf_counter() - t0) / 100 * 1e3, 2)
                t0 = time.perf_counter()
                for _ in range(5):
                    snap = env.snapshot()
                    env.restore(snap, render=False)
                out["snapshot_restore_ms"] = round((time.perf_counter() - t0) / 5 * 1e3, 2)
                from vlaprobe.online.strategies import sample_candidates
                from vlaprobe.policies import EpisodeContext, make_policy

                pol = make_policy("scripted_expert", task, temperature=1.5)
                obs = env.reset(0, 0)
                pol.reset(EpisodeContext("libero_goal", task, env.instruction, 0, 0, env))
                for K in (8, 16):
                    t0 = time.perf_counter()
                    sample_candidates(pol, obs, 0, 0, K, 5)
                    out[f"stand_in_sample_K{K}_ms"] = round((time.perf_counter() - t0) * 1e3, 1)
            env.close()
    return out


def measure_features_and_probe() -> dict:
    import pyarrow as pa
    import torch

    from vlaprobe.backbones import make_backbone
    from vlaprobe.probes import RidgeProbe
    from vlaprobe.storage.frames import encode_png

    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    frames = pa.table(
        {"image": [encode_png(rng.integers(0, 255, (128, 128, 3), dtype=np.uint8)) for _ in range(16)]}
    )
    bb = make_backbone({"name": "e", "kind": "efficientnet_lite0", "layers": ["head"]})
    bb.extract(frames)  # load and warm
    t0 = time.perf_counter()
    for _ in range(3):
        bb.extract(frames)
    out = {"efficientnet_batch16_ms_per_frame": round((time.perf_counter() - t0) / 3 / 16 * 1e3, 2)}
    X = rng.standard_normal((21600, 1280)).astype(np.float32)
    y = X[:, :10].sum(1) + rng.standard_normal(21600)
    groups = np.repeat(np.arange(100), 216)
    t0 = time.perf_counter()
    RidgeProbe(alphas=np.logspace(-3, 3, 13), cv=5).fit(X, y, groups)
    out["probe_fit_21600x1280_s"] = round(time.perf_counter() - t0, 2)
    return out


def run_stages(run: Path) -> dict:
    """Summed Snakemake benchmark seconds (wall and CPU) and job counts per stage of a finished run. Snakemake
    samples a job's CPU time periodically, so short jobs' CPU is undercounted: read it as a lower bound."""
    sums, cpu, counts = defaultdict(float), defaultdict(float), defaultdict(int)
    for tsv in (run / "results" / "benchmarks").rglob("*.tsv"):
        stage = tsv.relative_to(run / "results" / "benchmarks").parts[0]
        for part in ("diagnostic", "rescue"):
            if stage == "online" and part in tsv.parts:
                stage = f"online {part}"
        header, *rows = tsv.read_text().splitlines()
        row = dict(zip(header.split("\t"), rows[-1].split("\t")))
        sums[stage] += float(row["s"])
        try:
            cpu[stage] += float(row.get("cpu_time", "nan"))
        except ValueError:  # "NA": the job ended before Snakemake's first sample
            cpu[stage] += float("nan")
        counts[stage] += 1
    return {
        s: {"jobs": counts[s], "job_min": round(sums[s] / 60, 1), "cpu_min": round(cpu[s] / 60, 1)}
        for s in sorted(sums)
    }


def paper_online(
    cfg: dict, m: dict, gpu_sample_s: float, gpu_features_s: float, steps: float, workers: int
) -> dict:
    """GPU-hours of the paper config's online stage, one job per GPU at a time on a node of ``workers`` cores."""
    render = m["render_ms"]["libero/256px/2cam"] / 1e3
    step = m["step_ms"] / 1e3
    hours = defaultdict(float)
    episodes = defaultdict(int)
    for fam in cfg["online"]["families"]:
        K, h = fam["K"], fam["h"]
        replans = steps / h
        n = len(fam["servers"]) * fam["episodes_per_server"] * len(fam["tasks"])
        per_replan = {
            "greedy": gpu_sample_s + h * step + render,
            "random": gpu_sample_s + h * step + render,  # K candidates in one batched sample
            "value": (
                gpu_sample_s
                + -(-K // workers) * (h * step + render)
                + gpu_features_s
                + 2 * m["snapshot_restore_ms"] / 1e3
                + h * step
            ),
        }
        for s in fam["strategies"]:
            hours[s] += n * replans * per_replan[s] / 3600
            episodes[s] += n
    return {
        "episodes": dict(episodes),
        "gpu_hours": {s: round(v, 1) for s, v in hours.items()},
        "gpu_hours_total": round(sum(hours.values()), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", type=Path, help="a finished default run (its results/benchmarks)")
    ap.add_argument("--wall-min", type=float, help="that run's measured wall time, minutes")
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--paper-config", default="config/paper.yaml")
    ap.add_argument(
        "--gpu-sample-s",
        type=float,
        default=0.25,
        help="ASSUMED: one batched Pi0.5 sample of K chunks on the GPU, seconds",
    )
    ap.add_argument(
        "--gpu-features-s",
        type=float,
        default=0.1,
        help="ASSUMED: Pi0.5 prefix features of K candidate observations on the GPU, seconds",
    )
    ap.add_argument("--steps", type=float, default=250, help="ASSUMED: mean steps of an online episode")
    ap.add_argument("--node-cores", type=int, default=16)
    ap.add_argument("--nodes", type=int, nargs="+", default=[1, 4, 16])
    args = ap.parse_args()
    from vlaprobe.config import load_config

    measured = {**measure_sim(), **measure_features_and_probe()}
    out: dict = {"measured_on_this_machine": measured}
    if args.run:
        stages = run_stages(args.run)
        total = sum(s["job_min"] for s in stages.values())
        cpu = sum(s["cpu_min"] for s in stages.values())
        out["default_run"] = {
            "stages": stages,
            "job_min_total": round(total, 1),
            "cpu_min_total": round(cpu, 1),
            "model_wall_min": round(total / args.cores, 1),
            "measured_wall_min": args.wall_min,
        }
        if args.wall_min:
            out["default_run"]["cores_busy"] = round(cpu / (args.wall_min * args.cores), 2)
    paper = paper_online(
        load_config(args.paper_config),
        measured,
        args.gpu_sample_s,
        args.gpu_features_s,
        args.steps,
        args.node_cores - 1,
    )
    paper["assumptions"] = {
        "gpu_sample_s": args.gpu_sample_s,
        "gpu_features_s": args.gpu_features_s,
        "mean_steps": args.steps,
        "branch_workers": args.node_cores - 1,
        "one_online_job_per_gpu": True,
    }
    paper["wall_hours_by_nodes"] = {n: round(paper["gpu_hours_total"] / n, 1) for n in args.nodes}
    paper["paper_reported_gpu_hours"] = (
        147.0  # appendix compute table: n x (greedy + random + value) mean wall
    )
    out["paper_online_stage"] = paper
    report(
        __file__,
        out,
        f"the paper config's online stage: {paper['gpu_hours_total']:.1f} GPU-hours under the stated GPU "
        f"assumptions (sample {args.gpu_sample_s} s, features {args.gpu_features_s} s a replan)",
    )


if __name__ == "__main__":
    main()
