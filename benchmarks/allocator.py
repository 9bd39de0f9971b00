"""What ``runtime.retain_freed_memory`` (glibc told to keep the memory it frees) saves a job: its CPU time,
system time and minor page faults, with glibc's default allocator beside it, in fresh processes taking
turns, and whether their outputs are equal (timing columns aside).

Two workloads of a finished run (``--workdir``, where its ``results/`` are):
``features``: EfficientNet-Lite0 over one rollout shard (a feature job); ``value``: one value-guided online
episode (a value job's unit: K branches from exact snapshots, their end frames scored by the online probe).

    python benchmarks/allocator.py --workdir . --workloads features value --rounds 3
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from harness import interleaved, median, report

from vlaprobe.online.job import TIME_KEYS

REFERENCE = "glibc's default allocator, which hands freed blocks back to the kernel"

TIMING = {"wall_s", *TIME_KEYS}  # an episode row's timing columns


def child(workload: str, retain: bool, workdir: str, config: str, task: str, out: str) -> None:
    """One workload in this (fresh) process, with or without the retained allocator."""
    from vlaprobe.runtime import retain_freed_memory

    if retain and not retain_freed_memory():
        raise SystemExit("not glibc: nothing to compare")
    from vlaprobe.config import (
        backbone_batch_size,
        backbone_entry,
        backbone_thread_counts,
        load_config,
        online_job_threads,
        online_params,
        online_probe,
        result,
    )

    cfg = load_config(config)
    if workload == "features":
        from vlaprobe.features import run_feature_shard

        rollout = Path(workdir) / result("rollout_shard", suite="libero_goal", task=task, block=0)
        run_feature_shard(
            backbone_entry(cfg, "efficientnet_lite0"),
            str(rollout),
            {"blocks.10": f"{out}/blocks.10.parquet", "head": f"{out}/head.parquet"},
            batch_size=backbone_batch_size(cfg, "efficientnet_lite0"),
            threads=backbone_thread_counts(cfg)["efficientnet_lite0"],
        )  # the rule's
    else:
        from vlaprobe.online import OnlineJob, run_online_job

        settings = online_params(cfg, "hard3", "s1", task, "value")
        probe = Path(workdir) / result("probe_output", kind="probe", **online_probe(cfg))
        settings["probe"] = {**settings["probe"], "path": str(probe)}
        settings["episodes"] = 1
        job = OnlineJob(**settings, **online_job_threads(cfg, cfg["online"]["threads"]))  # the rule's threads
        run_online_job(job, f"{out}/episodes.parquet", f"{out}/replans.parquet")


def measure(args: argparse.Namespace, workload: str, retain: bool, out: str) -> dict[str, float]:
    """Run one child and read its resource usage as the kernel counted it (this process's waited-for
    children, before and after: the children run one at a time)."""
    cmd = [
        sys.executable,
        __file__,
        "--child",
        workload,
        "--retain",
        str(int(retain)),
        "--workdir",
        args.workdir,
        "--config",
        args.config,
        "--task",
        args.task[workload],
        "--out",
        out,
    ]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode:
        raise SystemExit(f"{workload} child failed:\n{proc.stderr[-3000:]}")
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    user, sys_ = after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime
    return {
        "wall_s": wall,
        "cpu_s": user + sys_,
        "user_s": user,
        "sys_s": sys_,
        "minor_faults": after.ru_minflt - before.ru_minflt,
    }


def tables(out: str) -> dict[str, object]:
    import polars as pl

    frames = {p.name: pl.read_parquet(p) for p in sorted(Path(out).glob("*.parquet"))}
    return {name: df.drop([c for c in df.columns if c in TIMING]) for name, df in frames.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workdir", default=".", help="a finished run: its rollout shard and online probe")
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--workloads", nargs="+", choices=["features", "value"], default=["features", "value"])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--retain", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--task", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, bool(args.retain), args.workdir, args.config, args.task, args.out)
        return
    args.task = {"features": "turn_on_the_stove", "value": "put_the_wine_bottle_on_the_rack"}
    result: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for workload in args.workloads:
            outs: dict[str, dict[str, object]] = {}

            def job(mode: str, workload: str = workload):
                def case(r: int) -> dict[str, float]:
                    out = f"{tmp}/{workload}-{mode}-{r}"
                    os.makedirs(out)
                    run = measure(args, workload, mode == "retained", out)
                    outs.setdefault(mode, tables(out))
                    return run

                return case

            runs = interleaved({m: job(m) for m in ("default", "retained")}, args.rounds, alternate=True)
            med = {m: {k: round(median([x[k] for x in v]), 2) for k in v[0]} for m, v in runs.items()}
            d, n = outs["default"], outs["retained"]
            result[workload] = {
                "median": med,
                "rounds": runs,
                "cpu_ratio": round(med["default"]["cpu_s"] / med["retained"]["cpu_s"], 3),
                "outputs_equal": d.keys() == n.keys() and all(d[k].equals(n[k]) for k in d),
            }
    headline = "; ".join(
        f"{w}: CPU {r['median']['retained']['cpu_s']} s retained against {r['median']['default']['cpu_s']} s "
        f"with glibc's default ({r['cpu_ratio']}x), system time {r['median']['retained']['sys_s']} against "
        f"{r['median']['default']['sys_s']} s, outputs equal: {r['outputs_equal']}"
        for w, r in result.items()
    )
    report(__file__, result, headline)


if __name__ == "__main__":
    main()
