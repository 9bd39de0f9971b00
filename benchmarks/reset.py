"""Seconds per episode start: LIBERO's reset, which rebuilds the simulator from its XML every episode
(``soft_reset=False``), against the reset in place that ``LiberoEnv`` does by default, side by side in one run.

Two envs of one task at the default config's camera, size and render quality; the rounds interleave them
so that machine load falls on both alike; the in-place env resets its constructor's simulator, so its
first reset is as cheap as the others (reported apart, with each env's build). Each round starts one episode
per env (the same initial state
and seed: reset, initial state, settle steps, first render) and steps a few seeded random actions, so that
the next reset has an episode to undo. Reports the median seconds per reset of each, the speed-up, and
whether the two envs ended every round in the same state (``sim_state`` and image).

    python benchmarks/reset.py [--task put_the_bowl_on_the_stove] [--rounds 6] [--steps 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from harness import interleaved, median, report

from vlaprobe.sim import make_env, select_backend

REFERENCE = "LIBERO's reset, which rebuilds the simulator from its XML (`soft_reset=False`)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="put_the_bowl_on_the_stove")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--steps", type=int, default=20, help="random actions after each reset")
    ap.add_argument("--quality", default="lowpoly")
    args = ap.parse_args()
    select_backend("egl")
    envs, built = {}, {}
    for name, soft in (("rebuild", False), ("in_place", True)):
        t0 = time.perf_counter()
        envs[name] = make_env(
            "libero_goal", args.task, ("agentview",), 128, 128, render_quality=args.quality, soft_reset=soft
        )
        built[name] = time.perf_counter() - t0

    def episode_start(env):
        def case(r: int):
            t0 = time.perf_counter()
            env.reset(r % 5, 100 + r)
            dt = time.perf_counter() - t0
            rng = np.random.default_rng(r)
            for _ in range(args.steps):
                env.step(np.r_[rng.uniform(-1, 1, 6), rng.choice([-1.0, 1.0])], render=False)
            return dt, (env.sim_state(), env.render()["agentview"])

        return case

    # round 0 is each env's first reset (reported apart: a build comes first)
    runs = interleaved({name: episode_start(env) for name, env in envs.items()}, args.rounds + 1)
    first = {name: v[0][0] for name, v in runs.items()}
    secs = {name: [dt for dt, _ in v[1:]] for name, v in runs.items()}
    same = all(
        np.array_equal(x, y) for a, b in zip(runs["rebuild"], runs["in_place"]) for x, y in zip(a[1], b[1])
    )
    med = {name: median(v) for name, v in secs.items()}
    result = {
        "task": args.task,
        "quality": args.quality,
        "rounds": args.rounds,
        "s_build": {k: round(v, 3) for k, v in built.items()},
        "s_first_reset": {k: round(v, 3) for k, v in first.items()},
        "s_per_reset": {k: round(v, 3) for k, v in med.items()},
        "s_per_reset_rounds": {k: [round(x, 3) for x in v] for k, v in secs.items()},
        "speedup": round(med["rebuild"] / med["in_place"], 1),
        "identical_states": bool(same),
    }
    report(
        __file__,
        result,
        f"in place {med['in_place']:.3f} s a reset against {med['rebuild']:.3f} s rebuilding "
        f"({result['speedup']}x), end states identical: {same}",
    )
    for env in envs.values():
        env.close()


if __name__ == "__main__":
    main()
