"""Accessors over a validated config: tasks, policy options per task (and per online family), backbones and
their layers, probe runs, the primary and the online probe."""

from __future__ import annotations

from typing import Any

from .schema import ConfigError


def tasks_of(cfg: dict) -> list[str]:
    """The configured task list ("all" = every task of the suite that the policy can run)."""
    if cfg["tasks"] != "all":
        return list(cfg["tasks"])
    from ..policies import expert_tasks
    from ..sim import list_tasks

    names = list_tasks(cfg["suite"])
    if cfg["policy"]["name"] == "scripted_expert":
        return [t for t in names if t in expert_tasks()]
    return names


def policy_options(cfg: dict, task: str) -> dict[str, Any]:
    """Constructor options of the configured policy for ``task`` (per-task temperature applied): the
    ``policy`` keys that this policy's config dataclass has (the scripted expert's knobs are not a VLA's)."""
    from ..policies import policy_option_names

    p = dict(cfg["policy"])
    name = p.pop("name")
    overrides = p.pop("task_temperature")
    if task in overrides:
        p["temperature"] = overrides[task]
    names = policy_option_names(name)
    return {k: v for k, v in p.items() if k in names}


def rollout_policy_options(cfg: dict, task: str) -> dict[str, Any]:
    """The policy options ``task`` rolls out with: a task of an online family takes the first such family's
    settings (its temperature and per-task overrides), so that the probe scoring that family's candidates
    is trained on trajectories of the policy it scores; any other task the ``policy`` section's."""
    from ..policies import policy_option_names

    names = policy_option_names(cfg["policy"]["name"])
    for fam in cfg["online"]["families"]:
        if task in fam["tasks"]:
            return {
                **policy_options(cfg, task),
                **{k: v for k, v in family_policy(fam, task).items() if k in names},
            }
    return policy_options(cfg, task)


def probe_data_mismatches(cfg: dict) -> dict[tuple[str, str], str]:
    """(family, task) -> how the family's policy settings differ from those the task's rollouts (the probe's
    training data) were made with; absent where they agree. Reported by check-config and the regime table."""
    out = {}
    for fam in cfg["online"]["families"]:
        for task in fam["tasks"]:
            mine = family_task_policy(cfg, fam, task)
            data = rollout_policy_options(cfg, task)
            diff = [
                f"{k} {data.get(k)} vs {mine.get(k)}"
                for k in sorted(set(mine) | set(data))
                if mine.get(k) != data.get(k)
            ]
            if diff:
                out[(fam["name"], task)] = "rollouts (probe data) vs family: " + ", ".join(diff)
    return out


def config_warnings(cfg: dict) -> list[str]:
    """What a valid config does that its user may not mean, one line each (``check-config`` prints them, the
    Snakefile logs them): an online family's task that no rollout covers (its scoring probe never saw the task)
    or whose rollouts ran under other policy settings than the family's (``probe_data_mismatches``)."""
    rolled = set(tasks_of(cfg))
    lines = []
    for fam in cfg["online"]["families"]:
        for task in fam["tasks"]:
            if task not in rolled:
                lines.append(
                    f"online family {fam['name']!r}, task {task!r}: not among the rollout tasks, so the "
                    f"scoring probe is trained without it (add it to tasks)"
                )
    for (family, task), what in probe_data_mismatches(cfg).items():
        if task in rolled:
            lines.append(
                f"online family {family!r}, task {task!r}: the scoring probe is trained on another policy "
                f"setting ({what})"
            )
    return lines


def backbone_thread_counts(cfg: dict) -> dict[str, int]:
    """Threads of every configured backbone's feature job, by backbone name."""
    from ..backbones import backbone_threads, make_backbone

    return {b["name"]: backbone_threads(make_backbone(b)) for b in cfg["backbones"]}


def backbone_layers(cfg: dict) -> dict[str, tuple[str, ...]]:
    """Layers of every configured backbone, by backbone name (the feature shards each job writes)."""
    from ..backbones import make_backbone

    return {b["name"]: tuple(make_backbone(b).layers) for b in cfg["backbones"]}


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
    raise ConfigError(
        f"no backbone named {name!r}; configured: {', '.join(b['name'] for b in cfg['backbones'])}"
    )


def family_entry(cfg: dict, name: str) -> dict[str, Any]:
    """The online family named ``name``."""
    fams = {f["name"]: f for f in cfg["online"]["families"]}
    if name not in fams:
        raise ConfigError(f"no online family {name!r}; configured: {', '.join(fams)}")
    return fams[name]


def first_server(cfg: dict, family: str) -> str:
    """The first server of an online family: the one whose episodes a single-episode job re-runs (filmstrips)
    or whose settings stand for all (they differ only in the seed)."""
    return next(iter(family_entry(cfg, family)["servers"]))


def backbone_batch_size(cfg: dict, name: str) -> int:
    """Frames per call of a backbone: its own ``batch_size``, else ``features.batch_size``."""
    return int(backbone_entry(cfg, name).get("batch_size", cfg["features"]["batch_size"]))


# Entry keys that say where and how big a backbone's jobs are, not what it computes (threads and batch size
# do change the floats, so a part must match them too: ``composite_parts`` compares them separately).
_JOB_KEYS = ("name", "layers", "threads", "batch_size", "mem_mb", "runtime")


def composite_parts(cfg: dict, name: str, stage: str = "features") -> dict[str, str] | None:
    """For a ``goal_conditioned`` backbone, the configured backbones that compute its two parts, ``{"image":
    name, "text": name}``, so that its jobs fuse their shards instead of running both encoders again; None
    where the config lacks either (its jobs then run them). A part matches where it computes the same floats:
    the same kind and options (the image part with every fused layer; the text part a ``minilm`` of the same
    ``text_model``), device (the image encoder's own where it has one), threads and batch size. Options are
    compared as written: a part that spells out a default the other leaves out does not match (the fused job
    then runs both encoders itself). ``stage="goal_swap"``: both parts get goal-swap shards."""
    entry = backbone_entry(cfg, name)
    if entry["kind"] != "goal_conditioned":
        return None
    threads, layers = backbone_thread_counts(cfg), backbone_layers(cfg)
    image = dict(entry["image"])
    for key in ("device", "threads"):
        if key in entry:
            image.setdefault(key, entry[key])
    swaps = set(goal_swap_backbones(cfg)) if stage == "goal_swap" else None

    def same_job(b: dict, device: str) -> bool:
        return (
            b["name"] != name
            and threads[b["name"]] == threads[name]
            and backbone_batch_size(cfg, b["name"]) == backbone_batch_size(cfg, name)
            and str(b.get("device", "cpu")) == device
            and (swaps is None or b["name"] in swaps)
        )

    def computes(b: dict, want: dict) -> bool:
        return canonical({k: v for k, v in b.items() if k not in _JOB_KEYS + ("device",)}) == canonical(
            {k: v for k, v in want.items() if k not in _JOB_KEYS + ("device",)}
        )

    img = next(
        (
            b["name"]
            for b in cfg["backbones"]
            if same_job(b, str(image.get("device", "cpu")))
            and computes(b, image)
            and set(layers[name]) <= set(layers[b["name"]])
        ),
        None,
    )
    text = next(
        (
            b["name"]
            for b in cfg["backbones"]
            if same_job(b, str(entry.get("device", "cpu")))
            and b["kind"] == "minilm"
            and b.get("text_model") == entry.get("text_model")
        ),
        None,
    )
    return {"image": img, "text": text} if img and text else None


def goal_swap_backbones(cfg: dict) -> list[str]:
    """Names of the backbones that get goal-swap shards."""
    swap = cfg["goal_swap"]["backbones"]
    return [b["name"] for b in cfg["backbones"]] if swap == "all" else list(swap)


def text_backbones(cfg: dict) -> list[str]:
    """Names of the backbones that embed the instruction alone (``minilm``): one instruction-embedding job
    each, which their feature and goal-swap jobs read instead of loading the model."""
    return [b["name"] for b in cfg["backbones"] if b["kind"] == "minilm"]


def embedding_source(cfg: dict, name: str, threads: int) -> str | None:
    """The sentence backbone whose stored instruction embeddings backbone ``name`` reads in a job at ``threads``
    instead of loading its own encoder (the online scorer, whose jobs run both encoders themselves): ``name``
    itself for a ``minilm``, else a ``minilm`` of the same ``text_model`` and device as a ``goal_conditioned``
    one; whose embedding job runs at the same threads (the floats depend on them). None where none is."""
    entry = backbone_entry(cfg, name)
    if entry["kind"] not in ("minilm", "goal_conditioned"):
        return None
    counts = backbone_thread_counts(cfg)

    def same(b: dict) -> bool:
        return (
            b["kind"] == "minilm"
            and b.get("text_model") == entry.get("text_model")
            and str(b.get("device", "cpu")) == str(entry.get("device", "cpu"))
            and counts[b["name"]] == threads
        )

    return next((b["name"] for b in cfg["backbones"] if same(b)), None)


def suite_instructions(cfg: dict) -> dict[str, str]:
    """Every task of the configured suite and its instruction (the goals a goal swap draws from)."""
    from ..sim import get_task, list_tasks

    return {t: get_task(cfg["suite"], t).instruction for t in list_tasks(cfg["suite"])}


def probe_backbones(cfg: dict) -> list[str]:
    """Names of the backbones that get probes."""
    sel = cfg["probes"]["backbones"]
    return [b["name"] for b in cfg["backbones"]] if sel == "all" else list(sel)


def primary_probe(cfg: dict) -> dict[str, Any]:
    """The primary probe (backbone, layer, target, split, seed), defaults filled and checked."""
    from ..backbones import make_backbone

    p, probes = dict(cfg["probes"]["primary"]), cfg["probes"]
    names = probe_backbones(cfg)
    if not names:
        raise ConfigError("probes.backbones: no backbone to probe")
    if "backbone" not in p:
        plain = [n for n in names if not make_backbone(backbone_entry(cfg, n)).oracle]
        p["backbone"] = (plain or names)[0]
    if p["backbone"] not in names:
        raise ConfigError(
            f"probes.primary.backbone: {p['backbone']!r} is not probed; probed: {', '.join(names)}"
        )
    layers = make_backbone(backbone_entry(cfg, p["backbone"])).layers
    p.setdefault("layer", layers[-1])
    p.setdefault("target", probes["targets"][0])
    p.setdefault("split", probes["splits"][0])
    p.setdefault("seed", probes["seeds"][0])
    for key, valid in (
        ("layer", layers),
        ("target", probes["targets"]),
        ("split", probes["splits"]),
        ("seed", probes["seeds"]),
    ):
        if p[key] not in valid:
            raise ConfigError(
                f"probes.primary.{key}: {p[key]!r} is not configured; choose from {list(valid)}"
            )
    return p


def probe_info(cfg: dict, backbone: str, layer: str) -> dict[str, Any]:
    """What a probe's metrics record about its features: backbone, kind, layer, oracle."""
    from ..backbones import make_backbone

    bb = make_backbone(backbone_entry(cfg, backbone))
    return {"backbone": backbone, "kind": bb.spec.kind, "layer": layer, "oracle": bool(bb.oracle)}


def probe_settings(cfg: dict, target: str, split: str, seed: int | str) -> dict[str, Any]:
    """Keyword arguments of :func:`vlaprobe.probes.run_probe` for one probe job."""
    p = cfg["probes"]
    return {
        "target": target,
        "split": split,
        "seed": int(seed),
        "test_fraction": p["test_fraction"],
        "cv": p["cv"],
        "alphas": list(p["alphas"]),
        "gamma": cfg["rollouts"]["gamma"],
    }


def online_probe(cfg: dict) -> dict[str, Any]:
    """The probe that scores online candidates: online.probe over probes.primary."""
    return {**primary_probe(cfg), **cfg["online"]["probe"]}


# Family keys that override the policy's options of that family's jobs.
FAMILY_POLICY_KEYS = ("temperature", "perception_temperature")


def family_policy(fam: dict, task: str) -> dict[str, Any]:
    """The policy options an online family sets for one of its tasks: the family's own keys, then that task's
    ``task_overrides`` (each hard task can sit in its own regime inside one pooled family)."""
    opts = {k: fam[k] for k in FAMILY_POLICY_KEYS if k in fam}
    return {**opts, **fam.get("task_overrides", {}).get(task, {})}


def family_task_policy(cfg: dict, fam: dict, task: str) -> dict[str, Any]:
    """The policy options an online family's jobs run ``task`` with: the policy's, then the family's."""
    return {**policy_options(cfg, task), **family_policy(fam, task)}
