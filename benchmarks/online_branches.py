"""One value-guided online job with its K simulator branches in 1 process and spread over N, side by side
in one run: wall time per episode, the speed-up, and whether the outputs are bit-identical (timing aside).

The job is the config's (family, server, task) value job (``config.online_params``), scored by the online
probe of a finished run (``--workdir``: where its ``results/`` are).

    python benchmarks/online_branches.py --workdir . --task open_the_middle_drawer_of_the_cabinet \
        --episodes 1 --workers 1 2
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import polars as pl
from harness import report

from vlaprobe.config import load_config, online_params, online_probe, result
from vlaprobe.online import OnlineJob, run_online_job
from vlaprobe.online.job import TIME_KEYS

REFERENCE = "the same value job with its K branches in one process"

TIMING = ["wall_s", *TIME_KEYS]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--workdir", default=".", help="the run whose online probe scores the candidates")
    ap.add_argument("--family", default="hard3")
    ap.add_argument("--server", default="s1")
    ap.add_argument("--task", default="open_the_middle_drawer_of_the_cabinet")
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    cfg = load_config(args.config)
    settings = online_params(cfg, args.family, args.server, args.task, "value")
    probe = Path(args.workdir) / result("probe_output", kind="probe", **online_probe(cfg))
    if not probe.exists():
        raise SystemExit(f"no online probe at {probe}: run the workflow there first (or pass --workdir)")
    settings["probe"] = {**settings["probe"], "path": str(probe)}
    settings["episodes"] = args.episodes
    out, tables = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in args.workers:
            ep, rp = Path(tmp) / f"w{w}.parquet", Path(tmp) / f"w{w}.replans.parquet"
            t0 = time.perf_counter()
            run_online_job(OnlineJob(**settings, branch_workers=w), str(ep), str(rp))
            wall = time.perf_counter() - t0
            tables[w] = (pl.read_parquet(ep).drop(TIMING), pl.read_parquet(rp))
            out[w] = {
                "wall_s": round(wall, 1),
                "wall_s_per_episode": round(wall / args.episodes, 1),
                "steps": int(tables[w][0]["steps"].sum()),
                "replans": int(tables[w][0]["replans"].sum()),
            }
    ref = args.workers[0]
    for w in args.workers:
        out[w][f"speedup_vs_{ref}"] = round(out[ref]["wall_s"] / out[w]["wall_s"], 3)
        out[w][f"bit_identical_to_{ref}"] = bool(
            tables[w][0].equals(tables[ref][0]) and tables[w][1].equals(tables[ref][1])
        )
    measured = {
        "task": args.task,
        "K": settings["K"],
        "h": settings["h"],
        "episodes": args.episodes,
        "workers": out,
    }
    report(
        __file__,
        measured,
        ", ".join(
            f"{w} worker(s) {o['wall_s_per_episode']} s an episode ({o[f'speedup_vs_{ref}']}x, identical: "
            f"{o[f'bit_identical_to_{ref}']})"
            for w, o in out.items()
        ),
    )


if __name__ == "__main__":
    main()
