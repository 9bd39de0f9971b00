"""Wall time of one value-guided replan against its floor, measured in the same run.

Floor = the policy's K samples + K x h simulator steps + K renders + one batched feature extraction and
probe scoring of the K candidate observations, each timed on its own at the same states. The value
replan adds snapshot/restore and bookkeeping on top. Also reports value/random and value/greedy replan
ratios (the paper's episode-level ratios: 2.06x and ~22x).

    python benchmarks/online_replan.py --task open_the_middle_drawer_of_the_cabinet --K 16 --replans 10
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from harness import report

REFERENCE = "the replan's floor: K samples, K x h steps, K renders and one batched feature extraction"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="config/config.yaml")
    ap.add_argument("--task", default="open_the_middle_drawer_of_the_cabinet")
    ap.add_argument("--K", type=int, default=16)
    ap.add_argument("--h", type=int, default=5)
    ap.add_argument("--replans", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()

    from vlaprobe.backbones import make_backbone
    from vlaprobe.config import backbone_entry, load_config, online_probe, policy_options
    from vlaprobe.online.scorer import ProbeScorer, observation_frames
    from vlaprobe.online.strategies import make_strategy, sample_candidates
    from vlaprobe.policies import EpisodeContext, make_policy
    from vlaprobe.probes import RidgeProbe
    from vlaprobe.seeds import env_seed, episode_seed
    from vlaprobe.sim import make_env

    cfg = load_config(args.config)
    p = online_probe(cfg)
    entry = backbone_entry(cfg, p["backbone"])
    s = cfg["sim"]
    env = make_env(
        cfg["suite"], args.task, tuple(s["cameras"]), s["height"], s["width"], 300, s["settle_steps"]
    )
    # A probe of the right dimension (its weights do not change the timing): fitted on random features.
    bb = make_backbone(entry)
    obs = env.reset(0, 0)
    consts = {"instruction": env.instruction, "suite": cfg["suite"], "task": args.task}
    dim = bb.extract(observation_frames(bb.columns, [obs], s["cameras"][0], consts))[p["layer"]].shape[1]
    rng = np.random.default_rng(0)
    probe = RidgeProbe(cv=2).fit(
        rng.standard_normal((200, dim)), rng.standard_normal(200), np.arange(200) % 4
    )
    path = "/tmp/vlaprobe_bench_probe.npz"
    np.savez(path, **probe.state())
    scorer = ProbeScorer(
        entry,
        p["layer"],
        path,
        cfg["suite"],
        args.task,
        env.instruction,
        s["cameras"][0],
        threads=args.threads,
    )
    policy = make_policy(cfg["policy"]["name"], args.task, **policy_options(cfg, args.task))
    seed = episode_seed(1111, cfg["suite"], args.task, 0)
    obs = env.reset(0, env_seed(seed))
    policy.reset(EpisodeContext(cfg["suite"], args.task, env.instruction, 0, seed, env))
    scorer.score([obs] * args.K)  # warm up the model
    strategies = {n: make_strategy(n) for n in ("greedy", "random", "value")}
    t = {
        k: []
        for k in ("value", "random", "greedy", "floor_policy", "floor_sim", "floor_render", "floor_features")
    }
    for r in range(args.replans):
        snap = env.snapshot()
        for name, strat in strategies.items():
            env.restore(snap, render=False)
            t0 = time.perf_counter()
            plan = strat.replan(env, policy, obs, seed, r, args.K, args.h, scorer)
            t[name].append(time.perf_counter() - t0)
        env.restore(snap, render=False)
        t0 = time.perf_counter()
        cands = sample_candidates(policy, obs, seed, r, args.K, args.h)
        t["floor_policy"].append(time.perf_counter() - t0)
        sim = rend = 0.0
        outs = []
        for c in cands:  # the floor's steps run back to back from restored states; restores not counted
            env.restore(snap, render=False)
            t0 = time.perf_counter()
            for a in c:
                o, *_ = env.step(a, render=False)
            sim += time.perf_counter() - t0
            t0 = time.perf_counter()
            o["images"] = env.render()
            rend += time.perf_counter() - t0
            outs.append(o)
        t["floor_sim"].append(sim)
        t["floor_render"].append(rend)
        t0 = time.perf_counter()
        scorer.score(outs)
        t["floor_features"].append(time.perf_counter() - t0)
        # advance the real episode by the value strategy's choice
        env.restore(snap, render=False)
        snap_end, obs = plan.end_state
        env.restore(snap_end, render=False)
    env.close()
    mean = {k: float(np.mean(v)) for k, v in t.items()}
    floor = mean["floor_policy"] + mean["floor_sim"] + mean["floor_render"] + mean["floor_features"]
    result = {
        "task": args.task,
        "K": args.K,
        "h": args.h,
        "replans": args.replans,
        "backbone": p["backbone"],
        "layer": p["layer"],
        **{f"{k}_s": v for k, v in mean.items()},
        "floor_s": floor,
        "value_over_floor": mean["value"] / floor,
        "value_over_random": mean["value"] / mean["random"],
        "value_over_greedy": mean["value"] / mean["greedy"],
    }
    report(
        __file__,
        result,
        f"a value replan (K={args.K}, h={args.h}) {mean['value']:.2f} s against its floor {floor:.2f} s "
        f"({result['value_over_floor']:.2f}x); {result['value_over_random']:.1f}x a random replan",
    )


if __name__ == "__main__":
    main()
