"""Plain-dict settings of one job (Snakemake ``params`` and the job dataclasses' kwargs): rollout shards,
online jobs and scorer-diagnostic jobs."""

from __future__ import annotations

from typing import Any

from .schema import ConfigError
from .selection import (
    backbone_entry,
    canonical,
    family_entry,
    family_task_policy,
    first_server,
    online_probe,
    rollout_policy_options,
)


def rollout_params(cfg: dict, suite: str, task: str, block: int) -> dict[str, Any]:
    """Plain-dict settings of one rollout shard (a Snakemake ``params`` value and ``RolloutJob`` kwargs)."""
    r, s = cfg["rollouts"], cfg["sim"]
    if not 0 <= block < r["blocks"]:
        raise ConfigError(f"block {block} out of range: rollouts.blocks = {r['blocks']}")
    return canonical(
        {
            "suite": suite,
            "task": task,
            "block": int(block),
            "episodes_per_block": r["episodes_per_block"],
            "seed": r["seed"],
            "gamma": r["gamma"],
            "replan_every": r["replan_every"],
            "mode": r["mode"],
            "policy": cfg["policy"]["name"],
            "policy_options": rollout_policy_options(cfg, task),
            "cameras": list(s["cameras"]),
            "height": s["height"],
            "width": s["width"],
            "max_steps": s["max_steps"],
            "settle_steps": s["settle_steps"],
            "render_backend": s["render_backend"],
            "render_quality": s["render_quality"],
            "observation_timing": s["observation_timing"],
        }
    )


def preflight_enabled(cfg: dict) -> bool:
    """Whether the DAG runs the preflight before its policy jobs (``auto``: a VLA policy)."""
    from ..policies import VLA_KINDS

    flag = cfg["preflight"]["enabled"]
    return cfg["policy"]["name"] in VLA_KINDS if flag == "auto" else bool(flag)


def preflight_params(cfg: dict) -> dict[str, Any]:
    """Plain-dict settings of the preflight (``PreflightJob`` kwargs): the policy as its section configures it
    for the preflight task, the simulator settings and the ``preflight`` section's sizes."""
    from .selection import policy_options

    p, s = cfg["preflight"], cfg["sim"]
    return canonical(
        {
            "suite": cfg["suite"],
            "task": p["task"],
            "episodes": p["episodes"],
            "min_success": p["min_success"],
            "seed": p["seed"],
            "replan_every": cfg["rollouts"]["replan_every"],
            "policy": cfg["policy"]["name"],
            "policy_options": policy_options(cfg, p["task"]),
            "cameras": list(s["cameras"]),
            "height": s["height"],
            "width": s["width"],
            "max_steps": s["max_steps"],
            "settle_steps": s["settle_steps"],
            "render_backend": s["render_backend"],
            "render_quality": s["render_quality"],
            "observation_timing": s["observation_timing"],
        }
    )


def diagnostic_params(cfg: dict, family: str, task: str) -> dict[str, Any]:
    """Plain-dict settings of one rescue-branch job of the scorer diagnostic (``calibration.run_rescue_branches``):
    the family's K, h and policy for ``task``, ``online.diagnostic``'s sizes; no probe (its scoring job has it)."""
    job = online_params(cfg, family, first_server(cfg, family), task, "value")  # any server: same settings
    d = cfg["online"]["diagnostic"]
    return canonical(
        {
            "suite": job["suite"],
            "task": task,
            "K": job["K"],
            "h": job["h"],
            "n_init": d["states"],
            "points": list(d["points"]),
            "seed": d["seed"],
            "max_steps": job["max_steps"],
            "policy": job["policy"],
            "policy_options": job["policy_options"],
            "camera": job["cameras"][0],
            "height": job["height"],
            "width": job["width"],
            "render_quality": job["render_quality"],
            "observation_timing": job["observation_timing"],
            # growth, where asked for (absent, a job runs exactly `states` states)
            **({"min_mixed": d["mixed_replans"]} if "mixed_replans" in d else {}),
            **({"max_branches": d["budget_branches"]} if "budget_branches" in d else {}),
        }
    )


def diagnostic_scoring_params(cfg: dict, family: str, task: str) -> dict[str, Any]:
    """Plain-dict settings of one scoring job of the scorer diagnostic (``calibration.run_scorer_diagnostic``
    minus its files): the online probe's backbone and layer, and where the branch ends came from."""
    job = online_params(cfg, family, first_server(cfg, family), task, "value")
    return canonical(
        {"probe": job["probe"], "suite": job["suite"], "task": task, "camera": job["cameras"][0]}
    )


def online_params(cfg: dict, family: str, server: str, task: str, strategy: str) -> dict[str, Any]:
    """Plain-dict settings of one online job (Snakemake params and ``OnlineJob`` kwargs, minus the probe
    file, which is the rule's input)."""
    f, s = family_entry(cfg, family), cfg["sim"]
    if server not in f["servers"]:
        raise ConfigError(
            f"no server {server!r} in online family {family!r}; its servers: {', '.join(f['servers'])}"
        )
    if task not in f["tasks"]:
        raise ConfigError(
            f"task {task!r} is not one of online family {family!r}'s tasks: {', '.join(f['tasks'])}"
        )
    opts = family_task_policy(cfg, f, task)
    probe = None
    from ..online.strategies import needs_probe

    if needs_probe(strategy):
        p = online_probe(cfg)
        probe = {"backbone": backbone_entry(cfg, p["backbone"]), "layer": p["layer"]}
    return canonical(
        {
            "family": family,
            "server": server,
            "server_seed": f["servers"][server],
            "suite": cfg["suite"],
            "task": task,
            "strategy": strategy,
            "episodes": f["episodes_per_server"],
            "K": f["K"],
            "h": f["h"],
            "policy": cfg["policy"]["name"],
            "policy_options": opts,
            "cameras": list(s["cameras"]),
            "height": s["height"],
            "width": s["width"],
            "max_steps": cfg["online"]["max_steps"],
            "settle_steps": s["settle_steps"],
            "render_backend": s["render_backend"],
            "render_quality": s["render_quality"],
            "observation_timing": s["observation_timing"],
            "probe": probe,
        }
    )


def screening_params(cfg: dict, family: str, task: str) -> dict[str, Any]:
    """Plain-dict settings of one screening job (``online.regime.run_screening``): the family's policy for
    ``task``, K and h, and its ``screening`` units and seed, physics only."""
    job = online_params(cfg, family, first_server(cfg, family), task, "greedy")  # any server: same settings
    s = family_entry(cfg, family)["screening"]
    return canonical(
        {
            "suite": job["suite"],
            "task": task,
            "units": s["units"],
            "seed": s["seed"],
            "K": job["K"],
            "h": job["h"],
            "max_steps": job["max_steps"],
            "policy": job["policy"],
            "policy_options": job["policy_options"],
            "family": family,
        }
    )


def design_params(cfg: dict, family: str) -> dict[str, Any]:
    """What a family's declared design fixes: its contrasts and the units and arms they are tested on."""
    f = family_entry(cfg, family)
    keys = ("tasks", "strategies", "servers", "episodes_per_server", "K", "h")
    design = {
        **dict(f["design"]),
        "secondary": sorted(f["design"].get("secondary", [])),
    }  # a set of contrasts
    return canonical({"family": family, **design, **{k: f[k] for k in keys}})


def declares_design(cfg: dict, family: str) -> bool:
    return bool(family_entry(cfg, family)["design"].get("primary"))


def planned_units(cfg: dict) -> dict[str, int]:
    """Paired units per task each online family plans (servers x episodes per server)."""
    return {f["name"]: len(f["servers"]) * f["episodes_per_server"] for f in cfg["online"]["families"]}


def learned_checkpoint() -> str:
    """The checkpoint the DAG's train_policy rule writes (the default of policy/backbone ``checkpoint``)."""
    from .paths import result

    return result("policy_checkpoint")


def reads_dag_checkpoint(entry: dict) -> bool:
    """Whether a ``policy`` section (``name: learned``) or a backbone entry (``kind: learned_policy``) reads
    the checkpoint the DAG trains (then its jobs take it as input)."""
    learned = entry["kind"] == "learned_policy" if "kind" in entry else entry.get("name") == "learned"
    return learned and entry.get("checkpoint") == learned_checkpoint()


def trains_policy(cfg: dict) -> bool:
    """Whether the config's policy or a backbone reads the DAG's learned-policy checkpoint (then the DAG
    records demonstrations and trains it)."""
    return reads_dag_checkpoint(cfg["policy"]) or any(reads_dag_checkpoint(b) for b in cfg["backbones"])


def demo_params(cfg: dict, suite: str, task: str, block: int) -> dict[str, Any]:
    """``RolloutJob`` kwargs of one demonstration shard: the task's scripted expert at the demonstration
    temperature, with the rollouts' simulator settings."""
    d = cfg["learned"]["demos"]
    if not 0 <= block < d["blocks"]:
        raise ConfigError(f"block {block} out of range: learned.demos.blocks = {d['blocks']}")
    job = rollout_params({**cfg, "rollouts": {**cfg["rollouts"], "blocks": d["blocks"]}}, suite, task, block)
    return canonical(
        {
            **job,
            "policy": "scripted_expert",
            "policy_options": {"temperature": d["temperature"]},
            "episodes_per_block": d["episodes_per_block"],
            "seed": d["seed"],
            "mode": "sample",
        }
    )


def learned_model_params(cfg: dict) -> dict[str, Any]:
    """``LearnedPolicyConfig`` kwargs of the DAG's learned policy."""
    return canonical(dict(cfg["learned"]["model"]))
