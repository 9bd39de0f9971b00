"""Seconds to build a LIBERO env in a fresh process, as every simulator job does: compiling the scene's XML
(``VLAPROBE_MODEL_CACHE=off``) against loading it from the model cache (``sim/model_cache.py``), side by
side in one run, with the two models compared.

Each build runs in a fresh Python process, so MuJoCo's in-process asset cache never helps; the rounds
interleave the two kinds so that machine load falls on both alike. The cache is a temporary directory,
filled by one build before the rounds. Reports the median seconds of the constructor (``make_env``) and of
the whole process for each, the speed-up, and whether every round's two models save to the same bytes.

    python benchmarks/model_cache.py [--task turn_on_the_stove] [--rounds 5]
"""

from __future__ import annotations

import argparse
import os
import tempfile

from harness import fresh, interleaved, median, report

JOB = """
import hashlib, json, sys, time
t0 = time.perf_counter()
import mujoco
import numpy as np
from vlaprobe.sim import make_env
t1 = time.perf_counter()
env = make_env("libero_goal", sys.argv[1], render_quality="lowpoly")
t2 = time.perf_counter()
xml = env.raw.model.get_xml()
from vlaprobe.sim.model_cache import load_or_compile
model = load_or_compile(xml)  # what the constructor got: compiled where the cache is off, else loaded
buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
mujoco.mj_saveModel(model, None, buf)
print(json.dumps({"build_s": t2 - t1, "sha256": hashlib.sha256(buf.tobytes()).hexdigest()}))
"""


REFERENCE = "compiling the scene's XML in every process (`VLAPROBE_MODEL_CACHE=off`)"


def run(task: str, cache: str) -> dict:
    out = fresh(JOB, task, env={"VLAPROBE_MODEL_CACHE": cache})
    return {**out, "process_s": out["wall_s"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="turn_on_the_stove")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        run(args.task, cache)  # fills the cache
        rows = interleaved(
            {"compile": lambda r: run(args.task, "off"), "cached": lambda r: run(args.task, cache)},
            args.rounds,
        )
        size = sum(os.path.getsize(os.path.join(cache, f)) for f in os.listdir(cache))
    med = {k: {m: median([r[m] for r in v]) for m in ("build_s", "process_s")} for k, v in rows.items()}
    same = all(a["sha256"] == b["sha256"] for a, b in zip(rows["compile"], rows["cached"]))
    result = {
        "task": args.task,
        "rounds": args.rounds,
        "median": med,
        "build_speedup": round(med["compile"]["build_s"] / med["cached"]["build_s"], 2),
        "cache_mb": round(size / 1e6, 1),
        "models_identical": same,
        "model_sha256": rows["cached"][0]["sha256"][:12],
    }
    report(
        __file__,
        result,
        f"an env builds in {med['cached']['build_s']:.2f} s from the cache against {med['compile']['build_s']:.2f} "
        f"s compiling ({result['build_speedup']}x); models identical: {same}",
    )


if __name__ == "__main__":
    main()
