"""Semantic checks of a validated config, before any job: suite, tasks, policy, backbones, probes and online
families must exist and fit together; each failure names the key and what is valid."""

from __future__ import annotations

import os
import re
from pathlib import Path

from .jobs import learned_checkpoint, reads_dag_checkpoint, trains_policy
from .schema import ConfigError, apply_schema, load_schema, load_yaml
from .selection import (
    FAMILY_POLICY_KEYS,
    backbone_layers,
    family_policy,
    online_probe,
    policy_options,
    primary_probe,
    probe_backbones,
    tasks_of,
)


def check_cameras(cfg: dict) -> None:
    """Every camera the config names (rendered, fed to the policy or to a backbone) is a LIBERO scene camera."""
    from ..sim import SCENE_CAMERAS

    named = [("sim.cameras", c) for c in cfg["sim"]["cameras"]]
    named += [("policy.cameras", c) for c in cfg["policy"].get("cameras", [])]
    named += [(f"backbones[{b['name']}].cameras", c) for b in cfg["backbones"] for c in b.get("cameras", [])]
    for where, cam in named:
        if cam not in SCENE_CAMERAS:
            raise ConfigError(
                f"{where}: unknown camera {cam!r}; LIBERO scenes have: {', '.join(SCENE_CAMERAS)}"
            )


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
    check_names(cfg)
    check_cameras(cfg)
    check_preflight(cfg)
    from ..backbones import make_backbone

    names = [b["name"] for b in cfg["backbones"]]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise ConfigError(f"backbones: names must be unique; repeated: {', '.join(dupes)}")
    for entry in cfg["backbones"]:
        check_device(f"backbones[{entry['name']}].device", entry)
        try:
            backbone = make_backbone(entry)
            if reads_dag_checkpoint(entry):  # the DAG trains it: its depth is the config's
                backbone.check_depth(int(cfg["learned"]["model"]["depth"]))
            elif hasattr(
                backbone, "check_layers_offline"
            ):  # model backbones: layer N against the checkpoint's depth
                backbone.check_layers_offline()
        except (KeyError, ValueError) as exc:
            raise ConfigError(f"backbones: {exc.args[0]}") from exc
        if "device" in entry and not hasattr(backbone, "device"):
            raise ConfigError(
                f"backbones[{entry['name']}].device: a {entry['kind']} backbone runs no model; "
                f"it takes no device"
            )
        check_learned_checkpoint(f"backbones[{entry['name']}]", entry)
    for key in ("goal_swap", "probes"):
        sel = cfg[key]["backbones"]
        unknown = [] if sel == "all" else [n for n in sel if n not in names]
        if unknown:
            raise ConfigError(
                f"{key}.backbones: unknown backbone(s) {unknown}; configured: {', '.join(names)}"
            )
    if probe_backbones(cfg):
        primary_probe(cfg)
    check_policy(cfg)
    check_online(cfg)
    check_chunks(cfg)
    check_probe_groups(cfg)
    swap = cfg["goal_swap"]["backbones"]
    if swap != "all":
        unknown = [n for n in swap if n not in names]
        if unknown:
            raise ConfigError(
                f"goal_swap.backbones: unknown backbone(s) {unknown}; configured: {', '.join(names)}"
            )
    for task in cfg["policy"]["task_temperature"]:
        if task not in valid:
            raise ConfigError(
                f"policy.task_temperature: unknown task {task!r}; valid tasks: {', '.join(valid)}"
            )


def _check_cameras(where: str, cameras: list[str], rendered: list[str]) -> None:
    """A VLA's cameras must be rendered, its first one first: that one is the rollouts' ``image`` column."""
    missing = [c for c in cameras if c not in rendered]
    if missing or cameras[0] != rendered[0]:
        raise ConfigError(
            f"{where}.cameras {cameras}: every camera must be in sim.cameras {rendered} and the first "
            f"must be sim.cameras[0] (the frames' `image` column)"
        )


def _check_vla_images(
    where: str, kind: str, model: str, revision: str | None, cameras: list[str], sim: dict
) -> None:
    """A VLA sees what its checkpoint was trained on: LIBERO's own rendering, at the size of its image features,
    from exactly its cameras. The render quality is checked always; size and cameras wherever the checkpoint
    is on this machine (its config.json; no weights load). An absent checkpoint fails later, at loading,
    naming the model."""

    from ..vla.model import camera_map

    if sim["render_quality"] != "libero":
        raise ConfigError(
            f"{where}: a {kind} checkpoint was trained on LIBERO's own rendering; sim.render_quality "
            f"{sim['render_quality']!r} changes the images it sees (set sim.render_quality: libero)"
        )
    checkpoint = _checkpoint_config(model, where, revision)
    if checkpoint is None:
        return
    feats = checkpoint.get("input_features", {})
    images = {k: f.get("shape") for k, f in feats.items() if f.get("type") == "VISUAL"}
    try:
        camera_map(kind, list(images), cameras)
    except ValueError as exc:
        raise ConfigError(f"{where}: {exc}") from exc
    for key, shape in images.items():
        if shape and tuple(shape[-2:]) != (sim["height"], sim["width"]):
            raise ConfigError(
                f"{where}: checkpoint {model!r} was trained on {shape[-2]}x{shape[-1]} images (image "
                f"feature {key!r}); sim renders {sim['height']}x{sim['width']} (set sim.height and "
                f"sim.width to {shape[-2]} and {shape[-1]})"
            )


DEVICE = re.compile(r"cpu|mps|cuda(:\d+)?")


def check_learned_checkpoint(where: str, entry: dict) -> None:
    """A learned policy or ``learned_policy`` backbone that reads a checkpoint the DAG does not train reads a
    file that is there (a missing one would fail every job that loads it)."""
    learned = entry.get("kind") == "learned_policy" or entry.get("name") == "learned"
    path = entry.get("checkpoint")
    if learned and path and not reads_dag_checkpoint(entry) and not Path(str(path)).expanduser().is_file():
        raise ConfigError(
            f"{where}.checkpoint: no learned-policy checkpoint at {path!r} (the DAG trains its own "
            f"where checkpoint is left out)"
        )


def check_device(where: str, entry: dict) -> None:
    """A torch device string: cpu, mps, cuda or cuda:N (a typo would fail only when the job moves its model)."""
    if "device" in entry and not (isinstance(entry["device"], str) and DEVICE.fullmatch(entry["device"])):
        raise ConfigError(f"{where}: {entry['device']!r} is not a torch device (cpu, cuda, cuda:N or mps)")


def _checkpoint_config(model: str, where: str, revision: str | None) -> dict | None:
    """A local VLA checkpoint's ``config.json`` (no weights load); None where the checkpoint is not on this
    machine (it then fails at loading, naming the model)."""
    import json

    from ..hub import ModelNotFoundError, local_checkpoint

    try:
        path = Path(local_checkpoint(model, where, revision))
    except ModelNotFoundError:
        return None
    try:
        return json.loads((path / "config.json").read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{where}: checkpoint {model!r} has no readable config.json ({exc})") from None


def policy_chunk_size(cfg: dict) -> tuple[int, str] | None:
    """The actions per chunk of the configured policy and where that number comes from, None where it is not
    known before the policy loads (a VLA checkpoint or learned-policy file not on this machine)."""
    from ..policies import VLA_KINDS

    pol = cfg["policy"]
    if pol["name"] == "scripted_expert":
        return int(pol["chunk_size"]), "policy.chunk_size"
    if reads_dag_checkpoint(pol):
        return int(cfg["learned"]["model"]["chunk_size"]), "learned.model.chunk_size"
    if pol["name"] in VLA_KINDS:
        checkpoint = _checkpoint_config(pol.get("model") or "", "policy", pol.get("revision"))
        if checkpoint and isinstance(checkpoint.get("chunk_size"), int):
            return int(checkpoint["chunk_size"]), f"the chunk_size of checkpoint {pol.get('model')!r}"
    return None


def check_chunks(cfg: dict) -> None:
    """Every replan executes at most a chunk: ``rollouts.replan_every`` and each family's ``h`` are within the
    policy's chunk (a longer cut would execute the chunk alone while every record said more), and the scripted
    experts that demonstrate the learned policy plan their default chunk."""
    from ..policies.scripted.expert import ScriptedExpertConfig

    cadences = [("rollouts.replan_every", cfg["rollouts"]["replan_every"])]
    cadences += [(f"online.families[{f['name']}].h", f["h"]) for f in cfg["online"]["families"]]
    chunk = policy_chunk_size(cfg)
    if chunk is not None:
        size, source = chunk
        for where, h in cadences:
            if h > size:
                raise ConfigError(
                    f"{where}: {h} actions per replan, but the policy's chunks have {size} ({source})"
                )
    demo_chunk = ScriptedExpertConfig().chunk_size
    if trains_policy(cfg) and cfg["rollouts"]["replan_every"] > demo_chunk:
        raise ConfigError(
            f"rollouts.replan_every: {cfg['rollouts']['replan_every']} actions per replan, but the "
            f"scripted experts that record the learned policy's demonstrations plan {demo_chunk}"
        )


# Names that become path components and Snakemake wildcards (the schema's patterns, matched whole: a YAML
# string's trailing newline passes a JSON Schema pattern ending in $).
NAME_PATTERNS = {
    "backbone": re.compile(r"[a-z0-9_]+"),
    "family": re.compile(r"[a-z0-9_]+"),
    "server": re.compile(r"[A-Za-z0-9_]+"),
}


def _check_names(what: str, where: str, names: list[str]) -> None:
    """Names that are path-safe whole and stay distinct on a case-insensitive file system."""
    seen: dict[str, str] = {}
    for name in names:
        if not isinstance(name, str):
            raise ConfigError(
                f"{where}: {what} name {name!r} is not a string ({type(name).__name__}); quote it in YAML"
            )
        if not NAME_PATTERNS[what].fullmatch(name):
            raise ConfigError(
                f"{where}: {what} name {name!r} is not path-safe (only {NAME_PATTERNS[what].pattern}, "
                f"nothing around it)"
            )
        folded = name.casefold()
        if folded in seen and seen[folded] != name:
            raise ConfigError(
                f"{where}: {what} names {seen[folded]!r} and {name!r} differ only in case: one path on a "
                f"case-insensitive file system"
            )
        seen[folded] = name


def check_names(cfg: dict) -> None:
    """Backbone, family and server names (path components of every artifact) and layer lists."""
    _check_names("backbone", "backbones", [b["name"] for b in cfg["backbones"]])
    _check_names("family", "online.families", [f["name"] for f in cfg["online"]["families"]])
    reserved = {"rescue", "diagnostic", "screening"} & {f["name"] for f in cfg["online"]["families"]}
    if reserved:
        raise ConfigError(
            f"online.families: {sorted(reserved)[0]!r} names a directory of results/online/ of its own; "
            f"name the family otherwise"
        )
    for fam in cfg["online"]["families"]:
        _check_names("server", f"online.families[{fam['name']}].servers", list(fam["servers"]))
    for b in cfg["backbones"]:
        layers = b.get("layers")
        if isinstance(layers, list):
            again = sorted({str(la) for la in layers if layers.count(la) > 1})
            if again:
                raise ConfigError(
                    f"backbones[{b['name']}].layers: {', '.join(again)} listed twice (one shard per layer)"
                )


def check_probe_groups(cfg: dict) -> None:
    """Each split the config probes can hold groups out and cross-validate the rest: a task's demo groups are its
    official initial states the rollouts visit (episode i starts from state i mod the task's count), the task
    split's groups are the tasks; ``probes.cv`` folds need as many training groups."""
    from ..probes import n_held_out
    from ..sim import get_task

    if not probe_backbones(cfg):
        return
    p, r = cfg["probes"], cfg["rollouts"]
    episodes = r["blocks"] * r["episodes_per_block"]
    tasks = tasks_of(cfg)
    for split in p["splits"]:
        try:
            if split == "task":
                train = len(tasks) - n_held_out(len(tasks), p["test_fraction"], "task split: tasks")
                what = f"{train} training task(s) of {len(tasks)}"
            else:
                train = 0
                for task in tasks:
                    n = min(episodes, get_task(cfg["suite"], task).n_init_states)
                    train += n - n_held_out(n, p["test_fraction"], f"demo split: initial states of {task}")
                what = f"{train} training initial-state group(s) over {len(tasks)} task(s)"
        except ValueError as exc:
            fix = (
                "add tasks or drop 'task' from probes.splits"
                if split == "task"
                else "raise rollouts.blocks x rollouts.episodes_per_block or drop 'demo' from probes.splits"
            )
            raise ConfigError(
                f"probes.splits: {exc} ({episodes} episodes per task, {len(tasks)} task(s)): {fix}"
            ) from None
        if p["cv"] > train:
            raise ConfigError(
                f"probes.cv: {p['cv']} folds, but the {split} split leaves {what}: lower probes.cv or "
                f"add episodes or tasks"
            )


def check_preflight(cfg: dict) -> None:
    """The policy's checkpoint and device are given where it needs them, the preflight's task exists in the
    suite, and where the DAG runs the preflight the policy can run that task."""
    from ..policies import VLA_KINDS, VLAConfig, expert_tasks
    from ..sim import UnknownTaskError, get_task
    from .jobs import preflight_enabled

    task, policy = cfg["preflight"]["task"], cfg["policy"]["name"]
    check_device("policy.device", cfg["policy"])
    check_learned_checkpoint("policy", cfg["policy"])
    if policy in VLA_KINDS and not cfg["policy"].get("model"):
        raise ConfigError(
            f"policy.model: policy {policy!r} needs a checkpoint (a local directory or a model id in "
            f"the local Hugging Face cache)"
        )
    try:  # checked even where the preflight is off: a typo would surface only once it is on
        get_task(cfg["suite"], task)
    except UnknownTaskError as exc:
        raise ConfigError(f"preflight.task: {exc}") from exc
    if not preflight_enabled(cfg):
        return
    if policy == "scripted_expert" and task not in expert_tasks():
        raise ConfigError(
            f"preflight.task: no scripted expert for {task!r}; tasks with experts: {', '.join(expert_tasks())}"
        )
    if policy in VLA_KINDS:
        try:
            VLAConfig(kind=policy, **policy_options(cfg, task))
        except (TypeError, ValueError) as exc:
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
        if (
            key not in ("name", "task_temperature")
            and key not in names
            and value != props[key].get("default")
        ):
            raise ConfigError(
                f"policy.{key}: policy {name!r} has no option {key!r}; its options: {sorted(names)}"
            )
    if name in VLA_KINDS:
        _check_cameras("policy", list(pol.get("cameras", ["agentview"])), list(cfg["sim"]["cameras"]))
        _check_vla_images(
            "policy",
            name,
            pol.get("model") or "",
            pol.get("revision"),
            list(pol.get("cameras", ["agentview"])),
            cfg["sim"],
        )
        fams = cfg["online"]["families"]
        for task in tasks_of(cfg):
            variants = [{}] + [
                {k: v for k, v in family_policy(f, task).items() if k in names}
                for f in fams
                if task in f["tasks"]
            ]
            for extra in variants:
                try:
                    VLAConfig(kind=name, **{**policy_options(cfg, task), **extra})
                except ValueError as exc:
                    raise ConfigError(f"policy: {exc}") from exc
    for b in cfg["backbones"]:
        if b["kind"] in VLA_KINDS:
            _check_cameras(
                f"backbones[{b['name']}]", list(b.get("cameras", ["agentview"])), list(cfg["sim"]["cameras"])
            )
            _check_vla_images(
                f"backbones[{b['name']}]",
                b["kind"],
                b.get("model") or "",
                b.get("revision"),
                list(b.get("cameras", ["agentview"])),
                cfg["sim"],
            )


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
                raise ConfigError(
                    f"{where}.servers: {mine[seed]!r} and {server!r} have the same seed {seed}: they "
                    f"would run identical episodes, counted as independent units"
                )
            mine[seed] = server
            if seed in owner and owner[seed][0] != fam["name"]:
                other, other_server = owner[seed]
                shared = fam["name"] in next(f for f in families if f["name"] == other).get(
                    "shares_servers_with", []
                ) or other in fam.get("shares_servers_with", [])
                if not shared:
                    raise ConfigError(
                        f"{where}.servers.{server}: seed {seed} is also family {other!r}'s server "
                        f"{other_server!r}; reuse on purpose with shares_servers_with: [{other}]"
                    )
            owner.setdefault(seed, (fam["name"], server))


def check_seed_roles(cfg: dict) -> None:
    """Base seeds of different roles are apart: equal base seeds give the same episode seeds (and initial
    states) on a task, so a screening, the rollouts a probe is trained on, or the scorer diagnostic would run
    the very episodes of the units an online family scores."""
    servers = {
        seed: f"online.families[{f['name']}].servers.{s}"
        for f in cfg["online"]["families"]
        for s, seed in f["servers"].items()
    }
    screens = {
        f["screening"]["seed"]: f"online.families[{f['name']}].screening.seed"
        for f in cfg["online"]["families"]
        if f["screening"]["units"]
    }
    for seed, where in screens.items():
        if seed in servers:
            raise ConfigError(
                f"{where}: {seed} is also {servers[seed]}: the screening would run the units it prices"
            )
    taken = {**screens, **servers}
    named = [("rollouts.seed", cfg["rollouts"]["seed"])]
    if cfg["online"]["diagnostic"]["families"]:
        named.append(("online.diagnostic.seed", cfg["online"]["diagnostic"]["seed"]))
    for where, seed in named:
        if seed in taken:
            raise ConfigError(
                f"{where}: {seed} is also {taken[seed]}: its episodes would be the ones that role "
                f"runs (equal base seeds give equal episode seeds)"
            )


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
            raise ConfigError(
                f"{where}.task_overrides: {outside[0]!r} is not one of the family's tasks {fam['tasks']}"
            )
        keys = [(f"{where}.{k}", k) for k in FAMILY_POLICY_KEYS if k in fam]
        keys += [(f"{where}.task_overrides[{t}].{k}", k) for t, over in overrides.items() for k in over]
        for path, key in keys:
            if key not in accepted:
                raise ConfigError(f"{path}: policy {cfg['policy']['name']!r} has no option {key!r}")
        for task in fam["tasks"]:
            if task not in valid:
                raise ConfigError(
                    f"online.families[{fam['name']}].tasks: unknown task {task!r}; valid: {', '.join(valid)}"
                )
            if cfg["policy"]["name"] == "scripted_expert":
                from ..policies import expert_tasks

                if task not in expert_tasks():
                    raise ConfigError(
                        f"online.families[{fam['name']}].tasks: no scripted expert for {task!r}"
                    )
    check_server_seeds(cfg["online"]["families"])
    check_seed_roles(cfg)
    for fam in cfg["online"]["families"]:
        check_design(fam)
        choosers = [s for s in fam["strategies"] if s != "greedy"]
        if choosers and fam["K"] < 2:
            raise ConfigError(
                f"online.families[{fam['name']}].K: {fam['K']} candidate: {', '.join(choosers)} would "
                f"choose among one, random's own draw (K >= 2)"
            )
        if fam["name"] in fam.get("shares_servers_with", []):
            raise ConfigError(f"online.families[{fam['name']}].shares_servers_with: the family itself")
    unknown = [f for f in cfg["online"]["diagnostic"]["families"] if f not in names]
    if unknown:
        raise ConfigError(f"online.diagnostic.families: unknown family {unknown[0]!r}; configured: {names}")
    from ..online.strategies import needs_probe

    if (
        any(needs_probe(s) for f in cfg["online"]["families"] for s in f["strategies"])
        or cfg["online"]["diagnostic"]["families"]
    ):
        if not probe_backbones(cfg):
            raise ConfigError("online: value/probe_only strategies need a probe, but no backbone is probed")
        p = online_probe(cfg)
        probes = cfg["probes"]
        if (
            p["backbone"] not in probe_backbones(cfg)
            or p["target"] not in probes["targets"]
            or p["split"] not in probes["splits"]
            or p["seed"] not in probes["seeds"]
        ):
            raise ConfigError(f"online.probe: {p} is not among the configured probe runs")
        layers = backbone_layers(cfg)[p["backbone"]]
        if p["layer"] not in layers:
            raise ConfigError(
                f"online.probe.layer: backbone {p['backbone']!r} writes no layer {p['layer']!r}; its "
                f"layers: {', '.join(layers)}"
            )


def check_design(fam: dict) -> None:
    """A declared design's contrasts are of the family's strategies, two different ones each, each pair once
    (``a-b`` and ``b-a`` test the same units); secondary contrasts, an alternative and a screening note need a
    primary contrast, and the primary is not also secondary."""
    where, design = f"online.families[{fam['name']}].design", fam.get("design", {})
    named = ([design["primary"]] if design.get("primary") else []) + list(design.get("secondary", []))
    if not design.get("primary"):
        extra = [k for k in ("secondary", "chosen_by") if design.get(k)]
        extra += ["alternative"] if design.get("alternative", "two-sided") != "two-sided" else []
        if extra:
            raise ConfigError(
                f"{where}.{extra[0]}: a design without a primary contrast declares nothing (set "
                f"design.primary)"
            )
    for c in named:
        a, b = c.split("-", 1)
        bad = [s for s in (a, b) if s not in fam["strategies"]]
        if bad or a == b:
            raise ConfigError(
                f"{where}: contrast {c!r} must be of two different strategies of the family "
                f"{fam['strategies']}"
            )
    if design.get("primary") in design.get("secondary", []):
        raise ConfigError(f"{where}.secondary: {design['primary']!r} is the primary contrast")
    pairs = [frozenset(c.split("-", 1)) for c in named]
    again = [c for c, pair in zip(named, pairs, strict=True) if pairs.count(pair) > 1]
    if again:
        raise ConfigError(f"{where}: contrast {again[-1]!r} tests the pair another declared contrast tests")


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
        make_backbone(
            {
                "name": "learned.model.image_layers",
                "kind": "efficientnet_lite0",
                "layers": list(model.image_layers),
            }
        )
    except ValueError as exc:
        raise ConfigError(f"learned.model: {exc}") from exc


def validate_config(config: dict, schema: dict | None = None) -> dict:
    """Validate against the schema and fill defaults (in a copy); then the semantic checks. Returns the config."""
    cfg = apply_schema(config, schema)
    fill_learned_checkpoints(cfg)
    check_config(cfg)
    check_learned(cfg)
    return cfg


def load_config(path: str | Path) -> dict:
    """The effective config of a file: exactly its keys, the schema's defaults for the rest, checked."""
    return validate_config(load_yaml(path))


def _merge(base: dict, over: dict) -> dict:
    """``over``'s keys over ``base``'s, nested mappings merged key by key (Snakemake's own layering rule)."""
    out = dict(base)
    for key, value in over.items():
        out[key] = (
            _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
        )
    return out


def _yaml_leaves(value):
    """A nested ``--config`` value with its leaves read as YAML scalars: Snakemake reads ``rollouts={blocks: 3}``
    with YAML's base loader, every leaf a string ('3'), which the schema would refuse as not an integer."""
    import yaml

    if isinstance(value, dict):
        return {k: _yaml_leaves(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_yaml_leaves(v) for v in value]
    return yaml.safe_load(value) if isinstance(value, str) and value.strip() else value


def workflow_config(
    configfiles: list[str | Path],
    command_line: dict | None = None,
    default: str | Path = "config/config.yaml",
) -> tuple[dict, dict]:
    """The effective config of a Snakemake run and where it came from: the ``--configfile`` files as given
    (several are layered in their order: asked for), else the workflow's default ``config/config.yaml``, with
    ``--config KEY=VALUE`` values over them; then the schema's defaults, checked. The default is never merged
    under a given file: a key a file leaves out takes the schema's default, not the CPU default's.

    Returns (config, provenance): provenance holds the files, the command-line values and ``sha``, the hash
    of the effective config, which the run's summary prints."""
    from ..storage.identity import config_sha

    files = [Path(f) for f in configfiles] or [Path(default)]
    raw: dict = {}
    for f in files:
        data = load_yaml(f)
        if not isinstance(data, dict):  # a list or a scalar at the top: nothing to layer
            raise ConfigError(f"{f}: a config must be a mapping, got {type(data).__name__}")
        raw = _merge(raw, data)
    overrides = {
        k: _yaml_leaves(v) if isinstance(v, (dict, list)) else v for k, v in dict(command_line or {}).items()
    }
    cfg = validate_config(_merge(raw, overrides))

    def shown(f: Path) -> str:  # relative to the working directory where the file lies under it
        rel = os.path.relpath(f.absolute())
        return f.as_posix() if rel.startswith("..") else Path(rel).as_posix()

    return cfg, {
        "files": [shown(f) for f in files],
        "given": bool(configfiles),
        "overrides": overrides,
        "sha": config_sha(cfg),
    }


def describe_source(source: dict) -> str:
    """One line naming a run's config: its files, any ``--config`` values and the effective config's hash."""
    over = ", ".join(f"{k}={v!r}" for k, v in source.get("overrides", {}).items())
    given = f" with --config {over}" if over else ""
    return f"{' + '.join(source['files'])}{given} (effective config sha {source['sha']})"
