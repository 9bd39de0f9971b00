# Shared helpers: config validation (schema + LIBERO names, before any job runs) and target lists.
from vlaprobe.config import (
    PROBE_OUTPUTS,
    ConfigError,
    LIGHT_JOB,
    backbone_batch_size,
    backbone_entry,
    backbone_gpu_counts,
    backbone_layers,
    backbone_resources,
    backbone_thread_counts,
    composite_parts,
    config_warnings,
    conda_env,
    demo_params,
    describe_source,
    diagnostic_params,
    diagnostic_scoring_params,
    embedding_source,
    family_entry,
    first_server,
    goal_swap_backbones,
    learned_checkpoint,
    learned_model_params,
    reads_dag_checkpoint,
    load_yaml,
    online_env,
    online_gpus,
    online_params,
    planned_units,
    declares_design,
    design_params,
    screening_params,
    online_mem_mb,
    online_threads,
    online_probe,
    primary_probe,
    probe_backbones,
    probe_data_mismatches,
    probe_info,
    probe_settings,
    result,
    policy_gpus,
    policy_mem_mb,
    rescue_runtime,
    preflight_enabled,
    preflight_params,
    rollout_params,
    suite_instructions,
    tasks_of,
    text_backbones,
    trains_policy,
    validate_config,
    workflow_config,
)
from pathlib import Path
from snakemake.logging import logger
from vlaprobe.online.strategies import needs_probe
from vlaprobe.reporting.summary import config_facts

try:
    # Exactly the --configfile(s) given (else the workflow's config/config.yaml) and --config values, the
    # schema's defaults, checked; duplicated YAML keys refused (Snakemake's own reading keeps the last one).
    _effective, CONFIG_SOURCE = workflow_config(
        workflow.config_settings.configfiles,
        dict(workflow.config_settings.config),
        Path(workflow.basedir) / "config" / "config.yaml",
    )
    config.clear()
    config.update(_effective)
except ConfigError as exc:
    raise WorkflowError(str(exc))
logger.info(f"vlaprobe: config {describe_source(CONFIG_SOURCE)}")
for _line in config_warnings(config):
    logger.warning(f"vlaprobe: warning: {_line}")

SUITE = config["suite"]
TASKS = tasks_of(config)
BLOCKS = list(range(config["rollouts"]["blocks"]))
LAYERS = backbone_layers(config)
THREADS = backbone_thread_counts(config)
GPUS = backbone_gpu_counts(config)
RESOURCES = backbone_resources(config)
# Environment files: envs/vla.yaml for the jobs that run a LeRobot VLA, envs/base.yaml for the rest.
POLICY_ENV = conda_env(config["policy"]["name"])
ONLINE_ENV = online_env(config)
BACKBONE_ENVS = {b["name"]: conda_env(b["kind"]) for b in config["backbones"]}
PRIMARY = primary_probe(config) if probe_backbones(config) else None
# the probe the online jobs score with, and its backbone
ONLINE_PROBE = online_probe(config) if PRIMARY else None
SCORER = ONLINE_PROBE["backbone"] if ONLINE_PROBE else None
# Composite backbones' parts, by (backbone, stage): config.composite_parts builds backbones, so once.
PARTS = {
    (b["name"], stage): composite_parts(config, b["name"], stage)
    for b in config["backbones"]
    for stage in ("features", "goal_swap")
}
TEXT_BACKBONES = text_backbones(config)
# the sentence backbone whose instruction embeddings the scorer reads (config.embedding_source)
SCORER_TEXT = (
    embedding_source(config, SCORER, config["online"]["threads"]) if SCORER else None
)
# ... and its table: an input of every job that scores candidates (none where no embedding job computes them)
SCORER_EMBEDDINGS = (
    [result("instruction_embeddings", backbone=SCORER_TEXT, suite=SUITE)]
    if SCORER_TEXT
    else []
)
DEMO_LAYERS = list(config["learned"]["model"]["image_layers"])
DEMO_BLOCKS = list(range(config["learned"]["demos"]["blocks"]))


wildcard_constraints:
    suite=r"[a-z0-9_]+",
    task=r"[a-z0-9_]+",
    block=r"\d+",
    backbone=r"[a-z0-9_]+",
    layer=r"[A-Za-z0-9_.]+",
    seed=r"\d+",
    family=r"[a-z0-9_]+",
    server=r"[A-Za-z0-9_]+",
    strategy=r"[a-z_]+",


def preflight_input(*_):
    """The preflight's result where this config runs one: an input of every job that runs the policy."""
    # ancient: a rerun preflight (new mtime) must not rerun every rollout and online job downstream
    return [ancient(result("preflight"))] if preflight_enabled(config) else []


def policy_checkpoint_input(*_):
    """The DAG's learned-policy checkpoint where the config's policy reads it: an input of every job that
    runs the policy (the preflight included)."""
    return [learned_checkpoint()] if reads_dag_checkpoint(config["policy"]) else []


def backbone_checkpoint_input(name):
    """The DAG's learned-policy checkpoint where backbone ``name`` reads it."""
    entry = backbone_entry(config, name)
    return [learned_checkpoint()] if reads_dag_checkpoint(entry) else []


def embedding_inputs(name):
    """The suite's instruction embeddings where backbone ``name`` embeds the instruction alone: an input of
    its feature and goal-swap jobs, which then load no model."""
    if name not in TEXT_BACKBONES:
        return {}
    return {"embeddings": result("instruction_embeddings", backbone=name)}


def part_inputs(name, stage):
    """Named inputs of a composite backbone's job: its parts' shards of the same rollout shard
    (``composite_parts``: one per fused layer, then the text), none where the config lacks them.
    """
    parts = PARTS[(name, stage)]
    if not parts:
        return {}
    inputs = {
        f"part_image_{i}": result(
            "feature_shard", stage=stage, backbone=parts["image"], layer=la
        )
        for i, la in enumerate(LAYERS[name])
    }
    text = parts["text"]
    inputs["part_text"] = result(
        "feature_shard", stage=stage, backbone=text, layer=LAYERS[text][0]
    )
    return inputs


def demo_shards():
    return expand(result("demo_shard"), suite=SUITE, task=TASKS, block=DEMO_BLOCKS)


def demo_feature_shards(layer):
    return expand(
        result("demo_feature_shard", layer=layer),
        suite=SUITE,
        task=TASKS,
        block=DEMO_BLOCKS,
    )


def rollout_shards():
    return expand(result("rollout_shard"), suite=SUITE, task=TASKS, block=BLOCKS)


def feature_shards(stage="features", backbones=None, layers=None):
    """Every shard of a feature stage ("features" or "goal_swap") for the given backbones (and layers)."""
    return [
        path
        for name in backbones or LAYERS
        for path in expand(
            result("feature_shard", stage=stage, backbone=name),
            layer=layers or LAYERS[name],
            suite=SUITE,
            task=TASKS,
            block=BLOCKS,
        )
    ]


def probe_runs(backbone=None, layer=None):
    """Every configured probe run (dicts of backbone, layer, target, split, seed), optionally of one layer."""
    p = config["probes"]
    return [
        dict(backbone=b, layer=la, target=t, split=s, seed=seed)
        for b in probe_backbones(config)
        if backbone in (None, b)
        for la in LAYERS[b]
        if layer in (None, la)
        for t in p["targets"]
        for s in p["splits"]
        for seed in p["seeds"]
    ]


def probe_path(run, kind):
    """Path of a probe run's output: kind is probe (.npz), metrics (.json) or predictions (.parquet)."""
    return result("probe_output", kind=kind, **run)


def probe_name(run):
    return "{backbone}/{layer} seed {seed}".format(**run)


def robustness_runs():
    """The primary probe's seed/layer robustness set: every seed and layer of its backbone, same target
    and split."""
    if PRIMARY is None:
        return []
    return [
        r
        for r in probe_runs(PRIMARY["backbone"])
        if r["target"] == PRIMARY["target"] and r["split"] == PRIMARY["split"]
    ]


def goal_swap_score_files():
    return [
        result("goal_swap_scores", backbone=b, layer=la)
        for b in goal_swap_backbones(config)
        if b in probe_backbones(config)
        for la in LAYERS[b]
    ]


def table_outputs():
    if PRIMARY is None:
        return []
    tables = ["representation", "matched_pairs"]
    if goal_swap_score_files():
        tables += ["goal_swap", "goal_swap_tasks"]
    return [f"results/tables/{t}.{ext}" for t in tables for ext in ("csv", "md", "tex")]


def online_episode_files():
    return [
        result(
            "online_episodes",
            family=f["name"],
            server=server,
            task=task,
            strategy=strategy,
        )
        for f in config["online"]["families"]
        for server in f["servers"]
        for task in f["tasks"]
        for strategy in f["strategies"]
    ]


def online_probe_input(wildcards):
    """The scoring probe's file, for the strategies that score candidates."""
    if not needs_probe(wildcards.strategy):
        return []
    return [probe_path(online_probe(config), "probe")]


def scorer_embedding_input(wildcards):
    """The scorer's instruction embeddings (``SCORER_EMBEDDINGS``), for the online strategies that score."""
    return SCORER_EMBEDDINGS if needs_probe(wildcards.strategy) else []


# Scheduling: the chain to the online probe first (rollouts, that probe's backbone and its parts, its fit),
# then the value episodes that wait for it, and the long rescue branches early, so none is left for last.
FIRST, EARLY = 20, 10


def probe_chain_backbones():
    """The online probe's backbone and the backbones whose shards it fuses."""
    if SCORER is None:
        return set()
    return {SCORER, *(PARTS[(SCORER, "features")] or {}).values()}


def backbone_priority(name):
    return EARLY if name in probe_chain_backbones() else 0


def probe_priority(wildcards):
    """EARLY for the fit of the probe the online jobs score with, 0 for the rest."""
    run = ONLINE_PROBE or {}
    keys = ("backbone", "layer", "target", "split", "seed")
    return EARLY if all(str(run.get(k)) == str(wildcards[k]) for k in keys) else 0


def online_priority(wildcards):
    return EARLY if needs_probe(wildcards.strategy) else 0


def diagnostic_units():
    """[family, task] of every scorer-diagnostic job (online.diagnostic.families)."""
    return [
        [f, t]
        for f in config["online"]["diagnostic"]["families"]
        for t in family_entry(config, f)["tasks"]
    ]


def diagnostic_outputs():
    if not diagnostic_units():
        return []
    return [f"results/tables/scorer_diagnostic.{ext}" for ext in ("csv", "md", "tex")]


def screening_units():
    """[family, task] of every screening job: the tasks of families with ``screening.units`` above 0."""
    return [
        [f["name"], t]
        for f in config["online"]["families"]
        if f["screening"]["units"]
        for t in f["tasks"]
    ]


def screening_input(wildcards):
    """The family's screenings, for the online jobs that score candidates: power is priced before any value
    episode (ancient: a rerun screening does not rerun the episodes)."""
    if not needs_probe(wildcards.strategy):
        return []
    return [
        ancient(result("online_screening", family=f, task=t))
        for f, t in screening_units()
        if f == wildcards.family
    ]


def design_input(wildcards):
    """The family's declared design, for every online job of a family that declares one (ancient: rewriting
    the same design does not rerun the episodes; a changed design is refused by its own rule).
    """
    if not declares_design(config, wildcards.family):
        return []
    return [ancient(result("online_design", family=wildcards.family))]


def designs():
    """{family: path} of every declared design."""
    return {
        f["name"]: result("online_design", family=f["name"])
        for f in config["online"]["families"]
        if declares_design(config, f["name"])
    }


def online_outputs():
    if not config["online"]["families"]:
        return []
    tables = ["online", "online_compute", "online_regime"]
    tables += ["online_power"] if screening_units() else []
    return [f"results/tables/{t}.{ext}" for t in tables for ext in ("csv", "md", "tex")]


def plot_inputs():
    """Report plot -> its input files by role, for the stages this config runs."""
    plots = {}
    if PRIMARY is not None:
        plots["representation"] = {"table": ["results/tables/representation.csv"]}
        plots["probe_layers"] = {
            "metrics": [probe_path(r, "metrics") for r in probe_runs()]
        }
        plots["matched_pairs"] = {"table": ["results/tables/matched_pairs.csv"]}
        if PRIMARY["target"] == "value_mc":  # success is read from the MC target itself
            plots["value_curves"] = {
                "predictions": [probe_path(PRIMARY, "predictions")]
            }
        if goal_swap_score_files():
            plots["goal_swap"] = {"table": ["results/tables/goal_swap_tasks.csv"]}
    if config["online"]["families"]:
        plots["online_success"] = {"strategies": ["results/online/strategies.csv"]}
        plots["online_compute"] = {
            "strategies": ["results/online/strategies.csv"],
            "table": ["results/tables/online_compute.csv"],
        }
    if diagnostic_units():
        plots["scorer_diagnostic"] = {"table": ["results/tables/scorer_diagnostic.csv"]}
    return plots


def video_outputs():
    """Per task, a held-out success beside a failure with the primary probe's value (value_mc primaries)."""
    if PRIMARY is None or PRIMARY["target"] != "value_mc":
        return []
    return expand(result("rollout_video"), suite=SUITE, task=TASKS)


def filmstrip_units():
    """[family, task] of every filmstrip: each value-guided family's tasks, from its first server."""
    return [
        [f["name"], t]
        for f in config["online"]["families"]
        if "value" in f["strategies"]
        for t in f["tasks"]
    ]


def filmstrip_outputs():
    return [result("filmstrip", family=f, task=t) for f, t in filmstrip_units()]


def report_outputs():
    return (
        [f"results/plots/{name}.svg" for name in plot_inputs()]
        + video_outputs()
        + filmstrip_outputs()
        + [
            "results/report/summary.md",
            "results/report/summary.html",
            "results/report/provenance.json",
        ]
    )
