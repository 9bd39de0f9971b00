"""Semantic checks of a validated config, before any job: suite, tasks, policy, backbones, probes and online
families must exist and fit together; each failure names the key and what is valid."""

from __future__ import annotations

from pathlib import Path

from .jobs import learned_checkpoint, reads_dag_checkpoint, trains_policy
from .schema import ConfigError, apply_schema, load_schema, load_yaml
from .selection import FAMILY_POLICY_KEYS, backbone_layers, family_policy, online_probe, policy_options, primary_probe, probe_backbones, tasks_of


def check_cameras(cfg: dict) -> None:
    """Every camera the config names (rendered, fed to the policy or to a backbone) is a LIBERO scene camera."""
    from ..sim import SCENE_CAMERAS

    named = [("sim.cameras", c) for c in cfg["sim"]["cameras"]]
    named += [("policy.cameras", c) for c in cfg["policy"].get("cameras", [])]
    named += [(f"backbones[{b['name']}].cameras", c) for b in cfg["backbones"] for c in b.get("cameras", [])]
    for where, cam in named:
        if cam not in SCENE_CAMERAS:
            raise ConfigError(f"{where}: unknown camera {cam!r}; LIBERO scenes have: {', '.join(SCENE_CAMERAS)}")


def check_config(cfg: dict) -> None:
    """Everything a job would later fail on, before any job: suite, tasks, policy, backbones, probes, goal
    swaps and online families exist and fit together (``check_policy``, ``check_online``)."""
    from ..policies import POLICIES, expert_tasks
    from ..sim import UnknownTaskError, get_task, list_tasks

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
    check_cameras(cfg)
    check_preflight(cfg)
    from ..backbones import make_backbone

    names = [b["name"] for b in cfg["backbones"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"backbones: names must be unique; repeated: {', '.join(dupes)}")
    for entry in cfg["backbones"]:
        try:
            backbone = make_backbone(entry)
            if reads_dag_checkpoint(entry):  # the DAG trains it: its depth is the config's
                backbone.check_depth(int(cfg["learned"]["model"]["depth"]))
            elif hasattr(backbone, "check_layers_offline"):  # model backbones: layer N against the checkpoint's depth
                backbone.check_layers_offline()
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


def _check_cameras(where: str, cameras: list[str], rendered: list[str]) -> None:
    """A VLA's cameras must be rendered, its first one first: that one is the rollouts' ``image`` column."""
    missing = [c for c in cameras if c not in rendered]
    if missing or cameras[0] != rendered[0]:
        raise ConfigError(f"{where}.cameras {cameras}: every camera must be in sim.cameras {rendered} and the first "
                          f"must be sim.cameras[0] (the frames' `image` column)")


def _check_vla_images(where: str, kind: str, model: str, revision: str | None, cameras: list[str],
                      sim: dict) -> None:
    """A VLA sees what its checkpoint was trained on: LIBERO's own rendering, at the size of its image features,
    from exactly its cameras. The render quality is checked always; size and cameras wherever the checkpoint
    is on this machine (its config.json; no weights load). An absent checkpoint fails later, at loading,
    naming the model."""
    import json

    from ..hub import ModelNotFoundError, local_checkpoint
    from ..vla.model import camera_map

    if sim["render_quality"] != "libero":
        raise ConfigError(f"{where}: a {kind} checkpoint was trained on LIBERO's own rendering; sim.render_quality "
                          f"{sim['render_quality']!r} changes the images it sees (set sim.render_quality: libero)")
    try:
        path = Path(local_checkpoint(model, where, revision))
    except ModelNotFoundError:
        return
    feats = json.loads((path / "config.json").read_text()).get("input_features", {})
    images = {k: f.get("shape") for k, f in feats.items() if f.get("type") == "VISUAL"}
    try:
        camera_map(kind, list(images), cameras)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    for key, shape in images.items():
        if shape and tuple(shape[-2:]) != (sim["height"], sim["width"]):
            raise ConfigError(f"{where}: checkpoint {model!r} was trained on {shape[-2]}x{shape[-1]} images (image "
                              f"feature {key!r}); sim renders {sim['height']}x{sim['width']} (set sim.height and "
                              f"sim.width to {shape[-2]} and {shape[-1]})")


def check_preflight(cfg: dict) -> None:
    """Where the DAG runs the preflight, its task exists in the suite and the policy can run it."""
    from ..policies import VLA_KINDS, VLAConfig, expert_tasks
    from ..sim import UnknownTaskError, get_task
    from .jobs import preflight_enabled

    if not preflight_enabled(cfg):
        return
    task, policy = cfg["preflight"]["task"], cfg["policy"]["name"]
    try:
        get_task(cfg["suite"], task)
    except UnknownTaskError as exc:
        raise ConfigError(f"preflight.task: {exc}") from exc
    if policy == "scripted_expert" and task not in expert_tasks():
        raise ConfigError(f"preflight.task: no scripted expert for {task!r}; tasks with experts: {', '.join(expert_tasks())}")
    if policy in VLA_KINDS:
        try:
            VLAConfig(kind=policy, **policy_options(cfg, task))
        except ValueError as exc:
            raise ConfigError(f"preflight: {exc}") from exc


def check_policy(cfg: dict) -> None:
    """Options the policy does not have are refused unless left at their defaults (the schema fills in the
    scripted expert's knobs for every policy); a VLA's options must build its config for every task and
    family, and its cameras must be rendered."""
    from ..policies import VLA_KINDS, VLAConfig, policy_option_names

    name, pol = cfg["policy"]["name"], cfg["policy"]
    names = policy_option_names(name)
    props = load_schema()["properties"]["policy"]["properties"]
    for key, value in pol.items():
        if key not in ("name", "task_temperature") and key not in names and value != props[key].get("default"):
            raise ConfigError(f"policy.{key}: policy {name!r} has no option {key!r}; its options: {sorted(names)}")
    if name in VLA_KINDS:
        _check_cameras("policy", list(pol.get("cameras", ["agentview"])), list(cfg["sim"]["cameras"]))
        _check_vla_images("policy", name, pol.get("model") or "", pol.get("revision"),
                          list(pol.get("cameras", ["agentview"])), cfg["sim"])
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
            _check_vla_images(f"backbones[{b['name']}]", b["kind"], b.get("model") or "", b.get("revision"),
                              list(b.get("cameras", ["agentview"])), cfg["sim"])


def check_server_seeds(families: list[dict]) -> None:
    """Two servers with one seed run identical episodes that the merge would count as independent units:
    refused within a family, and across families unless one lists the other in ``shares_servers_with``."""
    names = {f["name"] for f in families}
    owner: dict[int, tuple[str, str]] = {}
    for fam in families:
        where = f"online.families[{fam['name']}]"
        unknown = [n for n in fam.get("shares_servers_with", []) if n not in names]
        if unknown:
            raise ConfigError(f"{where}.shares_servers_with: unknown family {unknown[0]!r}")
        mine: dict[int, str] = {}
        for server, seed in fam["servers"].items():
            if seed in mine:
                raise ConfigError(f"{where}.servers: {mine[seed]!r} and {server!r} have the same seed {seed}: they "
                                  f"would run identical episodes, counted as independent units")
            mine[seed] = server
            if seed in owner and owner[seed][0] != fam["name"]:
                other, other_server = owner[seed]
                shared = fam["name"] in next(f for f in families if f["name"] == other).get("shares_servers_with", []) \
                    or other in fam.get("shares_servers_with", [])
                if not shared:
                    raise ConfigError(f"{where}.servers.{server}: seed {seed} is also family {other!r}'s server "
                                      f"{other_server!r}; reuse on purpose with shares_servers_with: [{other}]")
            owner.setdefault(seed, (fam["name"], server))


def check_online(cfg: dict) -> None:
    from ..policies import policy_option_names
    from ..sim import list_tasks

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
                from ..policies import expert_tasks

                if task not in expert_tasks():
                    raise ConfigError(f"online.families[{fam['name']}].tasks: no scripted expert for {task!r}")
    check_server_seeds(cfg["online"]["families"])
    unknown = [f for f in cfg["online"]["diagnostic"]["families"] if f not in names]
    if unknown:
        raise ConfigError(f"online.diagnostic.families: unknown family {unknown[0]!r}; configured: {names}")
    from ..online.strategies import needs_probe

    if any(needs_probe(s) for f in cfg["online"]["families"] for s in f["strategies"]) \
            or cfg["online"]["diagnostic"]["families"]:
        if not probe_backbones(cfg):
            raise ConfigError("online: value/probe_only strategies need a probe, but no backbone is probed")
        p = online_probe(cfg)
        probes = cfg["probes"]
        if p["backbone"] not in probe_backbones(cfg) or p["target"] not in probes["targets"] \
                or p["split"] not in probes["splits"] or p["seed"] not in probes["seeds"]:
            raise ConfigError(f"online.probe: {p} is not among the configured probe runs")
        layers = backbone_layers(cfg)[p["backbone"]]
        if p["layer"] not in layers:
            raise ConfigError(f"online.probe.layer: backbone {p['backbone']!r} writes no layer {p['layer']!r}; its "
                              f"layers: {', '.join(layers)}")


def fill_learned_checkpoints(cfg: dict) -> None:
    """A learned policy or ``learned_policy`` backbone without a ``checkpoint`` reads the one the DAG trains."""
    if cfg["policy"]["name"] == "learned":
        cfg["policy"].setdefault("checkpoint", learned_checkpoint())
    for b in cfg["backbones"]:
        if b["kind"] == "learned_policy":
            b.setdefault("checkpoint", learned_checkpoint())


def check_learned(cfg: dict) -> None:
    """Where the DAG trains the learned policy, every task has a scripted expert to demonstrate it, and the
    model settings build a config."""
    from ..learned import LearnedPolicyConfig
    from ..policies import expert_tasks

    if not trains_policy(cfg):
        return
    from ..backbones import make_backbone

    missing = [t for t in tasks_of(cfg) if t not in expert_tasks()]
    if missing:
        raise ConfigError(f"learned.demos: no scripted expert to demonstrate {missing[0]!r}")
    try:
        model = LearnedPolicyConfig(**cfg["learned"]["model"])
        make_backbone({"name": "learned.model.image_layers", "kind": "efficientnet_lite0",
                       "layers": list(model.image_layers)})
    except ValueError as exc:
        raise ConfigError(f"learned.model: {exc}") from exc
    if reads_dag_checkpoint(cfg["policy"]):
        cadences = [("rollouts.replan_every", cfg["rollouts"]["replan_every"])]
        cadences += [(f"online.families[{f['name']}].h", f["h"]) for f in cfg["online"]["families"]]
        for where, h in cadences:
            if h > model.chunk_size:
                raise ConfigError(f"{where}: {h} actions per replan, but the learned policy's chunks have "
                                  f"learned.model.chunk_size = {model.chunk_size}")


def validate_config(config: dict, schema: dict | None = None) -> dict:
    """Validate against the schema and fill defaults (in a copy); then the semantic checks. Returns the config."""
    cfg = apply_schema(config, schema)
    fill_learned_checkpoints(cfg)
    check_config(cfg)
    check_learned(cfg)
    return cfg


def load_config(path: str | Path) -> dict:
    return validate_config(load_yaml(path))
