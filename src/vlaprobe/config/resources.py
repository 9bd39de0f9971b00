"""Scheduler settings derived from a config: memory, runtime, threads and GPUs per job, and the environment
file (base or vla) a rule runs in."""

from __future__ import annotations

from .selection import backbone_entry, online_probe, probe_backbones


def is_vla(kind: str) -> bool:
    """Whether a policy name or backbone kind runs a LeRobot VLA (the `vla` extra and envs/vla.yaml)."""
    from ..policies import VLA_KINDS

    return kind in VLA_KINDS


def conda_env(*kinds: str) -> str:
    """The environment file (relative to a rule file) that jobs running these policies/backbones need: the
    `vla` one for LeRobot VLAs and for OpenVLA (its checkpoints' code needs the extra's timm)."""
    vla = any(is_vla(k) or k == "openvla" for k in kinds)
    return "../../envs/vla.yaml" if vla else "../../envs/base.yaml"


def policy_gpus(cfg: dict) -> int:
    """``gpu`` resource of a job that runs the configured policy: 1 for a VLA on a CUDA device."""
    return int(is_vla(cfg["policy"]["name"]) and bool(backbone_gpus(cfg["policy"])))


# Scheduler resources of a job: light (baselines, CPU encoders) or one that holds a multi-billion-parameter
# model in host memory while it moves to the GPU (the VLA/VLM kinds). A backbone's mem_mb/runtime override.
LIGHT_JOB = {"mem_mb": 3000, "runtime": 30}


HEAVY_JOB = {"mem_mb": 32000, "runtime": 120}


def _heavy(kind: str) -> bool:
    """The VLA/VLM kinds: LeRobot's (policies.VLA_KINDS) and transformers' (backbones.hf_vlm.KINDS)."""
    from ..backbones.hf_vlm import KINDS

    return is_vla(kind) or kind in KINDS


def backbone_resources(cfg: dict) -> dict[str, dict[str, int]]:
    """``mem_mb`` and ``runtime`` of every configured backbone's feature and goal-swap jobs, by name."""
    out = {}
    for b in cfg["backbones"]:
        kinds = [b["kind"], (b.get("image") or {}).get("kind", "")]
        base = HEAVY_JOB if any(_heavy(k) for k in kinds) else LIGHT_JOB
        out[b["name"]] = {k: int(b.get(k, v)) for k, v in base.items()}
    return out


def policy_mem_mb(cfg: dict) -> int:
    """``mem_mb`` of the jobs that run the configured policy (rollouts, online): a VLA holds its weights."""
    return HEAVY_JOB["mem_mb"] if is_vla(cfg["policy"]["name"]) else LIGHT_JOB["mem_mb"]


def rescue_runtime(cfg: dict) -> int:
    """``runtime`` (minutes) of a rescue-branch job: its states at a few minutes each on a CPU, at least
    four hours (the default's four states take minutes; a grown sample, hours)."""
    return max(240, 5 * cfg["online"]["diagnostic"]["states"])


def backbone_gpus(entry: dict) -> int:
    """GPUs a backbone's job asks the scheduler for (the ``gpu`` resource): 1 on a CUDA device, else 0."""
    devices = [entry.get("device", "cpu"), (entry.get("image") or {}).get("device", "cpu")]
    return int(any(str(d).startswith("cuda") for d in devices))


def backbone_gpu_counts(cfg: dict) -> dict[str, int]:
    """``gpu`` resource of every configured backbone's feature job, by backbone name."""
    return {b["name"]: backbone_gpus(b) for b in cfg["backbones"]}


def online_gpus(cfg: dict) -> int:
    """``gpu`` resource of an online job: a VLA policy or the scoring probe's backbone on CUDA needs one."""
    if not probe_backbones(cfg):
        return policy_gpus(cfg)
    return max(policy_gpus(cfg), backbone_gpus(backbone_entry(cfg, online_probe(cfg)["backbone"])))


BRANCH_WORKER_MB = 1500  # one branch worker: a LIBERO env and its render context (measured ~0.6-1 GB)


def _branches(strategy: str | None) -> bool:
    from ..online.strategies import make_strategy

    return strategy is not None and make_strategy(strategy).branches


def online_threads(cfg: dict, strategy: str | None = None) -> int:
    """``threads`` of an online job: its torch threads, and for a branching strategy its branch workers."""
    o = cfg["online"]
    return max(o["threads"], _workers(cfg)) if _branches(strategy) else o["threads"]


def online_job_threads(cfg: dict, rule_threads: int) -> dict[str, int]:
    """``OnlineJob`` kwargs from the rule's threads: torch keeps ``online.threads`` (a scorer's floats must
    not depend on the number of workers), the rest of the rule's threads are branch workers. Neither
    changes an episode, so neither is a rerun trigger."""
    o = cfg["online"]
    return {
        "threads": min(o["threads"], rule_threads),
        "branch_workers": min(o["branch_workers"], rule_threads),
    }


def _workers(cfg: dict) -> int:
    """Branch workers a job can use: ``online.branch_workers``, at most the largest K (one branch each)."""
    fams = cfg["online"]["families"]
    return min(cfg["online"]["branch_workers"], max(f["K"] for f in fams)) if fams else 1


def online_mem_mb(cfg: dict, strategy: str | None = None) -> int:
    """``mem_mb`` of an online job: the policy's and the scoring backbone's, whichever is larger, plus the
    branch workers of a branching strategy."""
    mem = policy_mem_mb(cfg)
    if probe_backbones(cfg):
        mem = max(mem, backbone_resources(cfg)[online_probe(cfg)["backbone"]]["mem_mb"])
    if _branches(strategy):
        mem += (_workers(cfg) - 1) * BRANCH_WORKER_MB
    return mem


def online_env(cfg: dict) -> str:
    """The environment file of online jobs: the VLA one where the policy or the scoring backbone is a VLA."""
    kinds = [cfg["policy"]["name"]]
    if probe_backbones(cfg):
        kinds.append(backbone_entry(cfg, online_probe(cfg)["backbone"])["kind"])
    return conda_env(*kinds)
