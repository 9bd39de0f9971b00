"""Milliseconds per physics-only control step: robosuite's own ``env.step`` against vlaprobe's
``control_step`` (``sim/control_step.py``), side by side in one run, with the states compared at the end.

Three envs of one task, reset to the same initial state, execute the same actions (the scripted expert's
greedy plan, recorded once, so the arm moves, grasps and carries): robosuite's step, ``control_step`` with
its 24 goal-free substeps in one compiled loop (``osc_law.osc_substeps``), and ``control_step`` calling
them one at a time from Python (``substep_calls``, the loop's reference). The rounds interleave them so
that machine load falls on all alike. Reports the median ms/step of each, the speed-ups, and whether the
final ``MjData`` (every physics-state array) and the controller state are identical.

    python benchmarks/control_step.py [--task put_the_bowl_on_the_stove] [--steps 150] [--rounds 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from harness import interleaved, median, report

from vlaprobe import seeds
from vlaprobe.policies import EpisodeContext, ScriptedExpert
from vlaprobe.sim import control_step, make_env

REFERENCE = "robosuite's own `env.step` (and control_step with one Python call per substep)"


def expert_actions(env, task: str, steps: int) -> np.ndarray:
    """The greedy expert's first ``steps`` actions from initial state 0 (replanning every 5 steps)."""
    expert = ScriptedExpert(task)
    obs = env.reset(0, seeds.env_seed(0))
    expert.reset(EpisodeContext("libero_goal", task, env.instruction, 0, 0, env))
    out = []
    for t in range(steps):
        if t % 5 == 0:
            chunk = expert.greedy_chunk(obs)
        out.append(np.clip(np.asarray(chunk[t % 5], dtype=np.float64), -1.0, 1.0))
        obs, *_ = env.step(out[-1], render=False)
    return np.stack(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="put_the_bowl_on_the_stove")
    ap.add_argument("--steps", type=int, default=150, help="control steps per round (one episode prefix)")
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    ours = make_env("libero_goal", args.task, cameras=())
    calls = make_env("libero_goal", args.task, cameras=())
    theirs = make_env("libero_goal", args.task, cameras=())
    actions = expert_actions(ours, args.task, args.steps)

    def robosuite_step(a):  # what LiberoEnv.step ran before control_step: robosuite's step, then a forward
        theirs._env.step(a)
        theirs._forward()

    compiled_loop = control_step.mujoco_c_functions

    def substep_calls(a):  # control_step without its compiled loop: one Python call per substep
        control_step.mujoco_c_functions = lambda: None
        try:
            calls.step(a, render=False)
        finally:
            control_step.mujoco_c_functions = compiled_loop

    def prefix(env, step):
        def case(_round: int) -> float:
            env.reset(0, seeds.env_seed(0))
            t0 = time.perf_counter()
            for a in actions:
                step(a)
            return (time.perf_counter() - t0) / len(actions) * 1e3

        return case

    cases = {
        "robosuite": prefix(theirs, robosuite_step),
        "substep_calls": prefix(calls, substep_calls),
        "control_step": prefix(ours, lambda a: ours.step(a, render=False)),
    }
    ms = interleaved(cases, args.rounds)

    def same(env) -> bool:
        return bool(
            np.array_equal(env.sim_state(), theirs.sim_state())
            and np.array_equal(env.sim.data.qacc_warmstart, theirs.sim.data.qacc_warmstart)
            and np.array_equal(env.sim.data.ctrl, theirs.sim.data.ctrl)
            and np.array_equal(env.raw.robots[0].controller.torques, theirs.raw.robots[0].controller.torques)
        )

    med = {k: median(v) for k, v in ms.items()}
    result = {
        "task": args.task,
        "steps": args.steps,
        "rounds": args.rounds,
        "compiled_loop": compiled_loop() is not None,
        "ms_per_step": {k: round(v, 2) for k, v in med.items()},
        "ms_per_step_rounds": {k: [round(x, 2) for x in v] for k, v in ms.items()},
        "speedup": round(med["robosuite"] / med["control_step"], 2),
        "speedup_over_substep_calls": round(med["substep_calls"] / med["control_step"], 2),
        "final_state_identical": same(ours) and same(calls),
    }
    report(
        __file__,
        result,
        f"control_step {med['control_step']:.2f} ms a step against robosuite's {med['robosuite']:.2f} "
        f"({result['speedup']}x) and {med['substep_calls']:.2f} with per-substep calls; final states identical: "
        f"{result['final_state_identical']}",
    )
    for env in (ours, calls, theirs):
        env.close()


if __name__ == "__main__":
    main()
