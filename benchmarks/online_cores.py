"""How the online stage scales with Snakemake's cores: the same online jobs run with `--cores 1` and with
`--cores N` in fresh work directories, in one run, and the wall-time ratio is reported (target >= 1.7x at
N = 2 on a 2-core machine).

The jobs are one family's (server, task, strategy) combinations from a config, cut to strategies that need
no probe (greedy, random) so that only online jobs run; each job is single-threaded (`online.threads`).

    python benchmarks/online_cores.py --config config/config.yaml --family hard3 \
        --tasks open_the_middle_drawer_of_the_cabinet --strategies greedy random
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml
from harness import report

REFERENCE = "the same online jobs run with `--cores 1`"

ROOT = Path(__file__).resolve().parents[1]


def run(config: Path, workdir: Path, cores: int, targets: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            "-m",
            "snakemake",
            "-s",
            str(ROOT / "Snakefile"),
            "--directory",
            str(workdir),
            *targets,
            "--cores",
            str(cores),
            "--configfile",
            str(config),
        ],  # targets first: --configfile takes a list
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--family", default="hard3")
    ap.add_argument("--tasks", nargs="+", help="a subset of the family's tasks (default: all of them)")
    ap.add_argument("--strategies", nargs="+", default=["greedy", "random"])
    ap.add_argument("--episodes", type=int, default=1, help="episodes per server (overrides the family's)")
    ap.add_argument("--cores", type=int, default=2)
    args = ap.parse_args()

    cfg = yaml.safe_load((ROOT / args.config).read_text())
    fam = next(f for f in cfg["online"]["families"] if f["name"] == args.family)
    tasks = list(args.tasks or fam["tasks"])
    unknown = sorted(set(tasks) - set(fam["tasks"]))
    if unknown:
        ap.error(f"tasks {unknown} are not in family {args.family!r}: {fam['tasks']}")
    fam.update(strategies=list(args.strategies), episodes_per_server=args.episodes, tasks=tasks)
    fam["task_overrides"] = {t: o for t, o in fam.get("task_overrides", {}).items() if t in tasks}
    cfg["online"]["families"] = [fam]
    targets = [
        f"results/online/{fam['name']}/{server}/{task}/{strategy}.parquet"
        for server in fam["servers"]
        for task in fam["tasks"]
        for strategy in fam["strategies"]
    ]
    with tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "config.yaml"
        config.write_text(yaml.safe_dump(cfg))
        walls = {cores: run(config, Path(tmp) / f"cores{cores}", cores, targets) for cores in (1, args.cores)}
    result = {
        "jobs": len(targets),
        "episodes_per_job": args.episodes,
        "wall_s": {str(k): round(v, 1) for k, v in walls.items()},
        "speedup": round(walls[1] / walls[args.cores], 2),
    }
    report(
        __file__,
        result,
        f"{len(targets)} online jobs in {walls[args.cores]:.0f} s at --cores {args.cores} against {walls[1]:.0f} s at "
        f"1 ({result['speedup']}x)",
    )


if __name__ == "__main__":
    main()
