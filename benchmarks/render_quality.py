"""Milliseconds per frame of each render quality on one LIBERO-Goal scene, side by side in one run.

One env per quality (``LiberoEnv(render_quality=...)``), all reset to the same initial state; the rounds
interleave the qualities so that machine load falls on all of them alike. Reports the median ms/frame per
quality, its ratio to ``libero`` (LIBERO's own rendering, the reference) and the mean absolute pixel
difference of the same physics state against ``libero``.

    python benchmarks/render_quality.py [--task push_the_plate_to_the_front_of_the_stove] [--size 128]
        [--frames 20] [--rounds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from harness import interleaved, median, report

from vlaprobe.sim import RENDER_QUALITIES, make_env, select_backend

REFERENCE = "LIBERO's own rendering (`libero`) of the same scene and state"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="push_the_plate_to_the_front_of_the_stove")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--frames", type=int, default=20, help="frames per quality per round")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    select_backend("egl")
    envs = {
        q: make_env("libero_goal", args.task, ("agentview",), args.size, args.size, render_quality=q)
        for q in RENDER_QUALITIES
    }
    images = {q: env.reset(0, 0)["images"]["agentview"] for q, env in envs.items()}

    def frames(env):
        def case(_round: int) -> float:
            env.render()  # warm
            t0 = time.perf_counter()
            for _ in range(args.frames):
                env.render()
            return (time.perf_counter() - t0) / args.frames * 1e3

        return case

    ms = interleaved({q: frames(env) for q, env in envs.items()}, args.rounds)
    ref = median(ms["libero"])
    out = {
        q: {
            "ms_per_frame": round(median(v), 1),
            "ms_per_frame_rounds": [round(x, 1) for x in v],
            "ratio_to_libero": round(median(v) / ref, 3),
            "mean_abs_pixel_diff": round(float(np.abs(images[q].astype(int) - images["libero"]).mean()), 2),
        }
        for q, v in ms.items()
    }
    result = {
        "task": args.task,
        "size": args.size,
        "frames": args.frames,
        "rounds": args.rounds,
        "qualities": out,
    }
    headline = ", ".join(
        f"{q} {v['ms_per_frame']} ms a frame ({v['ratio_to_libero']}x)" for q, v in out.items()
    )
    report(__file__, result, headline)
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
