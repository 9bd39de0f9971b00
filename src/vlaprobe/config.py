"""Workflow configuration: JSON-schema validation with defaults, name checks, and per-job settings.

The same functions serve the Snakefile (at parse time, before any job runs) and the ``vlaprobe`` CLI, so a
bad config fails the same way from both, naming the key and what is valid.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import jsonschema
import yaml

SCHEMA_PATH = Path(__file__).resolve().parents[2] / "config" / "schema.yaml"


class ConfigError(ValueError):
    """A configuration that fails the schema or names something that does not exist."""


def _with_defaults(validator_class):
    validate_props = validator_class.VALIDATORS["properties"]

    def set_defaults(validator, properties, instance, schema):
        if isinstance(instance, dict):
            for key, sub in properties.items():
                if "default" in sub and key not in instance:
                    instance[key] = copy.deepcopy(sub["default"])
        yield from validate_props(validator, properties, instance, schema)

    return jsonschema.validators.extend(validator_class, {"properties": set_defaults})


def load_schema(path: str | Path | None = None) -> dict:
    p = Path(path) if path else SCHEMA_PATH
    if not p.exists():
        raise ConfigError(f"config schema not found at {p}")
    return yaml.safe_load(p.read_text())


def validate_config(config: dict, schema: dict | None = None) -> dict:
    """Validate against the schema and fill defaults (in a copy); then check names. Returns the config."""
    if not isinstance(config, dict):
        raise ConfigError(f"a config must be a mapping, got {type(config).__name__}")
    cfg = copy.deepcopy(config)
    schema = schema or load_schema()
    validator = _with_defaults(jsonschema.Draft202012Validator)(schema)
    errors = sorted(validator.iter_errors(cfg), key=lambda e: list(e.absolute_path))
    if errors:
        lines = []
        for e in errors:
            where = ".".join(str(p) for p in e.absolute_path) or "(top level)"
            lines.append(f"  {where}: {e.message}")
        raise ConfigError("config does not match config/schema.yaml:\n" + "\n".join(lines))
    check_names(cfg)
    return cfg


def load_config(path: str | Path) -> dict:
    p = Path(path)
    if not p.exists():
        raise ConfigError(f"config file not found: {p}")
    return validate_config(yaml.safe_load(p.read_text()) or {})


def check_names(cfg: dict) -> None:
    """Suite, tasks and policy must exist; the scripted expert must have a recipe for every task."""
    from .policies import POLICIES, expert_tasks
    from .sim import UnknownTaskError, get_task, list_tasks

    try:
        valid = list_tasks(cfg["suite"])
    except UnknownTaskError as exc:
        raise ConfigError(f"suite: {exc}") from exc
    policy = cfg["policy"]["name"]
    if policy not in POLICIES:
        raise ConfigError(f"policy.name: unknown policy {policy!r}; known policies: {', '.join(POLICIES)}")
    for task in tasks_of(cfg):
        try:
            get_task(cfg["suite"], task)
        except UnknownTaskError as exc:
            raise ConfigError(f"tasks: {exc}") from exc
        if policy == "scripted_expert" and task not in expert_tasks():
            raise ConfigError(
                f"tasks: no scripted expert for {task!r} yet; tasks with experts: {', '.join(expert_tasks())}"
            )
    from .backbones import make_backbone

    names = [b["name"] for b in cfg["backbones"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"backbones: names must be unique; repeated: {', '.join(dupes)}")
    for entry in cfg["backbones"]:
        try:
            make_backbone(entry)
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"backbones: {exc.args[0]}") from exc
    for key in ("goal_swap", "probes"):
        sel = cfg[key]["backbones"]
        unknown = [] if sel == "all" else [n for n in sel if n not in names]
        if unknown:
            raise ConfigError(f"{key}.backbones: unknown backbone(s) {unknown}; configured: {', '.join(names)}")
    if probe_backbones(cfg):
        primary_probe(cfg)
    check_policy(cfg)
    check_online(cfg)
    swap = cfg["goal_swap"]["backbones"]
    if swap != "all":
        unknown = [n for n in swap if n not in names]
        if unknown:
            raise ConfigError(f"goal_swap.backbones: unknown backbone(s) {unknown}; configured: {', '.join(names)}")
    for task in cfg["policy"]["task_temperature"]:
        if task not in valid:
            raise ConfigError(f"policy.task_temperature: unknown task {task!r}; valid tasks: {', '.join(valid)}")


def tasks_of(cfg: dict) -> list[str]:
    """The configured task list ("all" = every task of the suite that the policy can run)."""
    if cfg["tasks"] != "all":
        return list(cfg["tasks"])
    from .policies import expert_tasks
    from .sim import list_tasks

    names = list_tasks(cfg["suite"])
    if cfg["policy"]["name"] == "scripted_expert":
        return [t for t in names if t in expert_tasks()]
    return names


def policy_options(cfg: dict, task: str) -> dict[str, Any]:
    """Constructor options of the configured policy for ``task`` (per-task temperature applied): the
    ``policy`` keys that this policy's config dataclass has (the scripted expert's knobs are not a VLA's)."""
    from .policies import policy_option_names

    p = dict(cfg["policy"])
    name = p.pop("name")
    overrides = p.pop("task_temperature")
    if task in overrides:
        p["temperature"] = overrides[task]
    names = policy_option_names(name)
    return {k: v for k, v in p.items() if k in names}


def is_vla(kind: str) -> bool:
    """Whether a policy name or backbone kind runs a LeRobot VLA (the `vla` extra and envs/vla.yaml)."""
    from .policies import VLA_KINDS

    return kind in VLA_KINDS


def conda_env(*kinds: str) -> str:
    """The environment file (relative to a rule file) that jobs running these policies/backbones need: the
    `vla` one for LeRobot VLAs and for OpenVLA (its checkpoints' code needs the extra's timm)."""
    vla = any(is_vla(k) or k == "openvla" for k in kinds)
    return "../../envs/vla.yaml" if vla else "../../envs/base.yaml"


def policy_gpus(cfg: dict) -> int:
    """``gpu`` resource of a job that runs the configured policy: 1 for a VLA on a CUDA device."""
    return int(is_vla(cfg["policy"]["name"]) and bool(backbone_gpus(cfg["policy"])))


def rollout_policy_options(cfg: dict, task: str) -> dict[str, Any]:
    """The policy options ``task`` rolls out with: a task of an online family takes the first such family's
    settings (its temperature and per-task overrides), so that the probe scoring that family's candidates
    is trained on trajectories of the policy it scores; any other task the ``policy`` section's."""
    from .policies import policy_option_names

    names = policy_option_names(cfg["policy"]["name"])
    for fam in cfg["online"]["families"]:
        if task in fam["tasks"]:
            return {**policy_options(cfg, task), **{k: v for k, v in family_policy(fam, task).items() if k in names}}
    return policy_options(cfg, task)


def probe_data_mismatches(cfg: dict) -> dict[tuple[str, str], str]:
    """(family, task) -> how the family's policy settings differ from those the task's rollouts (the probe's
    training data) were made with; absent where they agree. Reported by check-config and the regime table."""
    out = {}
    for fam in cfg["online"]["families"]:
        for task in fam["tasks"]:
            mine = {**policy_options(cfg, task), **family_policy(fam, task)}
            data = rollout_policy_options(cfg, task)
            diff = [f"{k} {data.get(k)} vs {mine.get(k)}" for k in sorted(set(mine) | set(data))
                    if mine.get(k) != data.get(k)]
            if diff:
                out[(fam["name"], task)] = "rollouts (probe data) vs family: " + ", ".join(diff)
    return out


def rollout_job(cfg: dict, suite: str, task: str, block: int) -> dict[str, Any]:
    """Plain-dict settings of one rollout shard (a Snakemake ``params`` value and ``RolloutJob`` kwargs)."""
    r, s = cfg["rollouts"], cfg["sim"]
    if not 0 <= block < r["blocks"]:
        raise ConfigError(f"block {block} out of range: rollouts.blocks = {r['blocks']}")
    return canonical({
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
    })


def backbone_layers(cfg: dict) -> dict[str, tuple[str, ...]]:
    """Layers of every configured backbone, by backbone name (the feature shards each job writes)."""
    from .backbones import make_backbone

    return {b["name"]: tuple(make_backbone(b).layers) for b in cfg["backbones"]}


def backbone_thread_counts(cfg: dict) -> dict[str, int]:
    """Threads of every configured backbone's feature job, by backbone name."""
    from .backbones import backbone_threads, make_backbone

    return {b["name"]: backbone_threads(make_backbone(b)) for b in cfg["backbones"]}


# Scheduler resources of a job: light (baselines, CPU encoders) or one that holds a multi-billion-parameter
# model in host memory while it moves to the GPU (the VLA/VLM kinds). A backbone's mem_mb/runtime override.
LIGHT_JOB = {"mem_mb": 3000, "runtime": 30}
HEAVY_JOB = {"mem_mb": 32000, "runtime": 120}


def _heavy(kind: str) -> bool:
    """The VLA/VLM kinds: LeRobot's (policies.VLA_KINDS) and transformers' (backbones.hf_vlm.KINDS)."""
    from .backbones.hf_vlm import KINDS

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


def backbone_gpus(entry: dict) -> int:
    """GPUs a backbone's job asks the scheduler for (the ``gpu`` resource): 1 on a CUDA device, else 0."""
    devices = [entry.get("device", "cpu"), (entry.get("image") or {}).get("device", "cpu")]
    return int(any(str(d).startswith("cuda") for d in devices))


def backbone_gpu_counts(cfg: dict) -> dict[str, int]:
    """``gpu`` resource of every configured backbone's feature job, by backbone name."""
    return {b["name"]: backbone_gpus(b) for b in cfg["backbones"]}


def canonical(obj):
    """``obj`` with every mapping's keys sorted: job params that do not depend on how a config is ordered
    (Snakemake compares params as written, so reordering keys would otherwise rerun jobs)."""
    if isinstance(obj, dict):
        return {k: canonical(obj[k]) for k in sorted(obj)}
    if isinstance(obj, (list, tuple)):
        return [canonical(v) for v in obj]
    return obj


def backbone_entry(cfg: dict, name: str) -> dict[str, Any]:
    for b in cfg["backbones"]:
        if b["name"] == name:
            return canonical(b)
    raise ConfigError(f"no backbone named {name!r}; configured: {', '.join(b['name'] for b in cfg['backbones'])}")


def backbone_batch_size(cfg: dict, name: str) -> int:
    """Frames per call of a backbone: its own ``batch_size``, else ``features.batch_size``."""
    return int(backbone_entry(cfg, name).get("batch_size", cfg["features"]["batch_size"]))


def goal_swap_backbones(cfg: dict) -> list[str]:
    """Names of the backbones that get goal-swap shards."""
    swap = cfg["goal_swap"]["backbones"]
    return [b["name"] for b in cfg["backbones"]] if swap == "all" else list(swap)


def suite_instructions(cfg: dict) -> dict[str, str]:
    """Every task of the configured suite and its instruction (the goals a goal swap draws from)."""
    from .sim import get_task, list_tasks

    return {t: get_task(cfg["suite"], t).instruction for t in list_tasks(cfg["suite"])}


def probe_backbones(cfg: dict) -> list[str]:
    """Names of the backbones that get probes."""
    sel = cfg["probes"]["backbones"]
    return [b["name"] for b in cfg["backbones"]] if sel == "all" else list(sel)


def primary_probe(cfg: dict) -> dict[str, Any]:
    """The primary probe (backbone, layer, target, split, seed), defaults filled and checked."""
    from .backbones import make_backbone

    p, probes = dict(cfg["probes"]["primary"]), cfg["probes"]
    names = probe_backbones(cfg)
    if not names:
        raise ConfigError("probes.backbones: no backbone to probe")
    if "backbone" not in p:
        plain = [n for n in names if not make_backbone(backbone_entry(cfg, n)).oracle]
        p["backbone"] = (plain or names)[0]
    if p["backbone"] not in names:
        raise ConfigError(f"probes.primary.backbone: {p['backbone']!r} is not probed; probed: {', '.join(names)}")
    layers = make_backbone(backbone_entry(cfg, p["backbone"])).layers
    p.setdefault("layer", layers[-1])
    p.setdefault("target", probes["targets"][0])
    p.setdefault("split", probes["splits"][0])
    p.setdefault("seed", probes["seeds"][0])
    for key, valid in (("layer", layers), ("target", probes["targets"]), ("split", probes["splits"]),
                       ("seed", probes["seeds"])):
        if p[key] not in valid:
            raise ConfigError(f"probes.primary.{key}: {p[key]!r} is not configured; choose from {list(valid)}")
    return p


def probe_info(cfg: dict, backbone: str, layer: str) -> dict[str, Any]:
    """What a probe's metrics record about its features: backbone, kind, layer, oracle."""
    from .backbones import make_backbone

    bb = make_backbone(backbone_entry(cfg, backbone))
    return {"backbone": backbone, "kind": bb.spec.kind, "layer": layer, "oracle": bool(bb.oracle)}


def probe_settings(cfg: dict, target: str, split: str, seed: int | str) -> dict[str, Any]:
    """Keyword arguments of :func:`vlaprobe.probes.run_probe` for one probe job."""
    p = cfg["probes"]
    return {"target": target, "split": split, "seed": int(seed), "test_fraction": p["test_fraction"],
            "cv": p["cv"], "alphas": list(p["alphas"])}


def online_probe(cfg: dict) -> dict[str, Any]:
    """The probe that scores online candidates: online.probe over probes.primary."""
    return {**primary_probe(cfg), **cfg["online"]["probe"]}


def online_gpus(cfg: dict) -> int:
    """``gpu`` resource of an online job: a VLA policy or the scoring probe's backbone on CUDA needs one."""
    if not probe_backbones(cfg):
        return policy_gpus(cfg)
    return max(policy_gpus(cfg), backbone_gpus(backbone_entry(cfg, online_probe(cfg)["backbone"])))


def online_mem_mb(cfg: dict) -> int:
    """``mem_mb`` of an online job: the policy's and the scoring backbone's, whichever is larger."""
    mem = policy_mem_mb(cfg)
    if probe_backbones(cfg):
        mem = max(mem, backbone_resources(cfg)[online_probe(cfg)["backbone"]]["mem_mb"])
    return mem


def online_env(cfg: dict) -> str:
    """The environment file of online jobs: the VLA one where the policy or the scoring backbone is a VLA."""
    kinds = [cfg["policy"]["name"]]
    if probe_backbones(cfg):
        kinds.append(backbone_entry(cfg, online_probe(cfg)["backbone"])["kind"])
    return conda_env(*kinds)


def _check_cameras(where: str, cameras: list[str], rendered: list[str]) -> None:
    """A VLA's cameras must be rendered, its first one first: that one is the rollouts' ``image`` column."""
    missing = [c for c in cameras if c not in rendered]
    if missing or cameras[0] != rendered[0]:
        raise ConfigError(f"{where}.cameras {cameras}: every camera must be in sim.cameras {rendered} and the first "
                          f"must be sim.cameras[0] (the frames' `image` column)")


def check_policy(cfg: dict) -> None:
    """Options the policy does not have are refused unless left at their defaults (the schema fills in the
    scripted expert's knobs for every policy); a VLA's options must build its config for every task and
    family, and its cameras must be rendered."""
    from .policies import VLA_KINDS, VLAConfig, policy_option_names

    name, pol = cfg["policy"]["name"], cfg["policy"]
    names = policy_option_names(name)
    props = load_schema()["properties"]["policy"]["properties"]
    for key, value in pol.items():
        if key not in ("name", "task_temperature") and key not in names and value != props[key].get("default"):
            raise ConfigError(f"policy.{key}: policy {name!r} has no option {key!r}; its options: {sorted(names)}")
    if name in VLA_KINDS:
        _check_cameras("policy", list(pol.get("cameras", ["agentview"])), list(cfg["sim"]["cameras"]))
        fams = cfg["online"]["families"]
        for task in tasks_of(cfg):
            variants = [{}] + [{k: v for k, v in family_policy(f, task).items() if k in names} for f in fams
                               if task in f["tasks"]]
            for extra in variants:
                try:
                    VLAConfig(kind=name, **{**policy_options(cfg, task), **extra})
                except ValueError as exc:
                    raise ConfigError(f"policy: {exc}") from exc
    for b in cfg["backbones"]:
        if b["kind"] in VLA_KINDS:
            _check_cameras(f"backbones[{b['name']}]", list(b.get("cameras", ["agentview"])), list(cfg["sim"]["cameras"]))


# Family keys that override the policy's options of that family's jobs.
FAMILY_POLICY_KEYS = ("temperature", "perception_temperature")


def family_policy(fam: dict, task: str) -> dict[str, Any]:
    """The policy options an online family sets for one of its tasks: the family's own keys, then that task's
    ``task_overrides`` (each hard task can sit in its own regime inside one pooled family)."""
    opts = {k: fam[k] for k in FAMILY_POLICY_KEYS if k in fam}
    return {**opts, **fam.get("task_overrides", {}).get(task, {})}


def check_online(cfg: dict) -> None:
    from .policies import policy_option_names
    from .sim import list_tasks

    valid = list_tasks(cfg["suite"])
    names = [f["name"] for f in cfg["online"]["families"]]
    if len(set(names)) != len(names):
        raise ConfigError(f"online.families: names must be unique, got {names}")
    accepted = policy_option_names(cfg["policy"]["name"])
    for fam in cfg["online"]["families"]:
        where = f"online.families[{fam['name']}]"
        overrides = fam.get("task_overrides", {})
        outside = [t for t in overrides if t not in fam["tasks"]]
        if outside:
            raise ConfigError(f"{where}.task_overrides: {outside[0]!r} is not one of the family's tasks {fam['tasks']}")
        keys = [(f"{where}.{k}", k) for k in FAMILY_POLICY_KEYS if k in fam]
        keys += [(f"{where}.task_overrides[{t}].{k}", k) for t, over in overrides.items() for k in over]
        for path, key in keys:
            if key not in accepted:
                raise ConfigError(f"{path}: policy {cfg['policy']['name']!r} has no option {key!r}")
        for task in fam["tasks"]:
            if task not in valid:
                raise ConfigError(f"online.families[{fam['name']}].tasks: unknown task {task!r}; valid: {', '.join(valid)}")
            if cfg["policy"]["name"] == "scripted_expert":
                from .policies import expert_tasks

                if task not in expert_tasks():
                    raise ConfigError(f"online.families[{fam['name']}].tasks: no scripted expert for {task!r}")
    unknown = [f for f in cfg["online"]["diagnostic"]["families"] if f not in names]
    if unknown:
        raise ConfigError(f"online.diagnostic.families: unknown family {unknown[0]!r}; configured: {names}")
    if any(s in ("value", "probe_only") for f in cfg["online"]["families"] for s in f["strategies"]) \
            or cfg["online"]["diagnostic"]["families"]:
        if not probe_backbones(cfg):
            raise ConfigError("online: value/probe_only strategies need a probe, but no backbone is probed")
        p = online_probe(cfg)
        probes = cfg["probes"]
        if p["backbone"] not in probe_backbones(cfg) or p["target"] not in probes["targets"] \
                or p["split"] not in probes["splits"] or p["seed"] not in probes["seeds"]:
            raise ConfigError(f"online.probe: {p} is not among the configured probe runs")


def diagnostic_job(cfg: dict, family: str, task: str) -> dict[str, Any]:
    """Plain-dict settings of one scorer-diagnostic job (``calibration.run_scorer_diagnostic`` kwargs minus the
    probe file): the family's K, h and policy for ``task``, the online probe, ``online.diagnostic``'s sizes."""
    job = online_job(cfg, family, next(iter({f["name"]: f for f in cfg["online"]["families"]}[family]["servers"])),
                     task, "value")
    d = cfg["online"]["diagnostic"]
    return canonical({
        "suite": job["suite"], "task": task, "K": job["K"], "h": job["h"], "n_init": d["states"],
        "points": list(d["points"]), "seed": d["seed"], "max_steps": job["max_steps"], "policy": job["policy"],
        "policy_options": job["policy_options"], "camera": job["cameras"][0], "height": job["height"],
        "width": job["width"], "probe": job["probe"],
    })


def online_job(cfg: dict, family: str, server: str, task: str, strategy: str) -> dict[str, Any]:
    """Plain-dict settings of one online job (Snakemake params and ``OnlineJob`` kwargs, minus the probe
    file, which is the rule's input)."""
    fams = {f["name"]: f for f in cfg["online"]["families"]}
    if family not in fams:
        raise ConfigError(f"no online family {family!r}; configured: {', '.join(fams)}")
    f, s = fams[family], cfg["sim"]
    opts = {**policy_options(cfg, task), **family_policy(f, task)}
    probe = None
    if strategy in ("value", "probe_only"):
        p = online_probe(cfg)
        probe = {"backbone": backbone_entry(cfg, p["backbone"]), "layer": p["layer"]}
    return canonical({
        "family": family, "server": server, "server_seed": f["servers"][server], "suite": cfg["suite"],
        "task": task, "strategy": strategy, "episodes": f["episodes_per_server"], "K": f["K"], "h": f["h"],
        "policy": cfg["policy"]["name"], "policy_options": opts, "cameras": list(s["cameras"]),
        "height": s["height"], "width": s["width"], "max_steps": cfg["online"]["max_steps"],
        "settle_steps": s["settle_steps"], "render_backend": s["render_backend"], "probe": probe,
    })
