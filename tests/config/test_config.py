"""Bad input fails before any simulation starts, naming what was wrong and what is valid."""

from __future__ import annotations

import copy
import re
import subprocess
import sys

import pytest
import yaml

from vlaprobe.config import ConfigError, load_config, rollout_params, validate_config
from vlaprobe.rollouts import RolloutJob, run_rollout_shard
from vlaprobe.sim import RenderBackendError

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

SPATIAL_TASK = "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate"


@pytest.fixture()
def cfg(tiny_config) -> dict:
    return yaml.safe_load(tiny_config.read_text())


def test_defaults_fill_in(cfg):
    full = validate_config({"suite": "libero_goal", "tasks": ["put_the_bowl_on_the_stove"]})
    assert full["sim"]["max_steps"] == 300 and full["rollouts"]["gamma"] == 0.99
    assert full["policy"]["name"] == "scripted_expert"


@pytest.mark.parametrize(
    "mutate, message",
    [
        (
            lambda c: c.update(suite="libero_gaol"),
            "unknown LIBERO suite 'libero_gaol'; known suites: libero_spatial",
        ),
        (lambda c: c.update(tasks=["turn_on_the_oven"]), "unknown task 'turn_on_the_oven'"),
        (
            lambda c: c.update(suite="libero_spatial", tasks=[SPATIAL_TASK]),
            f"no scripted expert for '{SPATIAL_TASK}'",
        ),
        (
            lambda c: c["online"]["families"][0].update(
                task_overrides={"put_the_bowl_on_the_stove": {"temperature": 2.0}}
            ),
            "'put_the_bowl_on_the_stove' is not one of the family's tasks",
        ),
        (
            lambda c: c["rollouts"].update(episodes_per_block=-2),
            "rollouts.episodes_per_block: -2 is less than",
        ),
        (lambda c: c["sim"].update(height="64"), "sim.height: '64' is not of type 'integer'"),
        (lambda c: c.pop("suite"), "'suite' is a required property"),
        (lambda c: c["sim"].update(render_backend="vulkan"), "sim.render_backend: 'vulkan' is not one of"),
        (lambda c: c["rollouts"].update(seeds=3), "Additional properties are not allowed ('seeds'"),
        (lambda c: c.update(policy={"name": "pi0"}), "unknown policy 'pi0'"),
        (
            lambda c: c["online"]["families"][0].update(servers={"s1": 1111, "s2": 1111}),
            "'s1' and 's2' have the same seed 1111",
        ),
        (lambda c: c["online"]["families"][0].update(servers={"s-1": 1111}), "'s-1' does not match"),
        (
            lambda c: c["online"]["families"].append({**c["online"]["families"][0], "name": "again"}),
            "seed 1111 is also family 'tiny''s server 's1'; reuse on purpose with shares_servers_with: [tiny]",
        ),
        (lambda c: c["online"]["families"][0].update(shares_servers_with=["nope"]), "unknown family 'nope'"),
        (
            lambda c: c["backbones"][0].update(layers=["blocks.16"]),
            "blocks.16 out of range: blocks.0..blocks.15",
        ),
        (
            lambda c: c["sim"].update(cameras=["agentveiw"]),
            "sim.cameras: unknown camera 'agentveiw'; LIBERO scenes have",
        ),
        (
            lambda c: c["online"].update(probe={"backbone": "efficientnet_lite0", "layer": "blocks.99"}),
            "online.probe.layer: backbone 'efficientnet_lite0' writes no layer 'blocks.99'; its layers: "
            "blocks.10, head",
        ),
    ],
)
def test_bad_configs_are_rejected_with_a_clear_message(cfg, mutate, message):
    bad = copy.deepcopy(cfg)
    mutate(bad)
    with pytest.raises(ConfigError) as err:
        validate_config(bad)
    assert message in str(err.value)


def test_a_family_sets_each_task_its_own_regime(cfg):
    from vlaprobe import config as c

    fam = cfg["online"]["families"][0]
    task = fam["tasks"][0]
    fam.update(
        temperature=3.0,
        perception_temperature=5.0,
        tasks=[task, "put_the_bowl_on_the_stove"],
        task_overrides={task: {"perception_temperature": 8.5}},
    )
    full = validate_config(cfg)
    mine = c.online_params(full, fam["name"], next(iter(fam["servers"])), task, "greedy")["policy_options"]
    other = c.online_params(
        full, fam["name"], next(iter(fam["servers"])), "put_the_bowl_on_the_stove", "greedy"
    )["policy_options"]
    assert (mine["temperature"], mine["perception_temperature"]) == (3.0, 8.5)
    assert (other["temperature"], other["perception_temperature"]) == (3.0, 5.0)


def test_a_family_task_rolls_out_under_the_family_policy(cfg):
    """The probe that scores a family's candidates is trained on rollouts of the family's policy: a family task
    rolls out with its settings, another task with the policy section's; a family whose settings differ from
    its tasks' rollouts (a second family, a sweep) is reported, not hidden."""
    from vlaprobe import config as c

    fam = cfg["online"]["families"][0]
    task = fam["tasks"][0]
    fam["task_overrides"] = {task: {"temperature": 2.5}}
    sweep = {
        **copy.deepcopy(fam),
        "name": "sweep",
        "temperature": 0.5,
        "task_overrides": {},
        "shares_servers_with": [fam["name"]],
    }
    cfg["online"]["families"].append(sweep)
    full = validate_config(cfg)
    assert rollout_params(full, "libero_goal", task, 0)["policy_options"]["temperature"] == 2.5
    other = next(t for t in full["tasks"] if t not in fam["tasks"])
    assert (
        rollout_params(full, "libero_goal", other, 0)["policy_options"]["temperature"]
        == full["policy"]["temperature"]
    )
    assert c.probe_data_mismatches(full) == {
        ("sweep", task): "rollouts (probe data) vs family: temperature 2.5 vs 0.5"
    }
    out = subprocess.run(
        [sys.executable, "-m", "vlaprobe.cli", "check-config", "--config", str(_dump(full, cfg))],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0 and f"online family 'sweep', task '{task}'" in out.stdout


def _dump(full: dict, cfg: dict):
    import tempfile
    from pathlib import Path

    path = Path(tempfile.mkdtemp()) / "cfg.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_block_out_of_range(cfg):
    with pytest.raises(ConfigError, match="block 5 out of range"):
        rollout_params(validate_config(cfg), "libero_goal", "put_the_bowl_on_the_stove", 5)


def test_unavailable_backend_stops_the_job_before_simulating(cfg, tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    c = validate_config(cfg)
    c["sim"]["render_backend"] = "glfw"
    job = RolloutJob(**rollout_params(c, "libero_goal", "put_the_bowl_on_the_stove", 0))
    import vlaprobe.sim as sim

    built = []
    monkeypatch.setattr(sim, "make_env", lambda *a, **k: built.append(a))
    monkeypatch.setattr(sim, "select_backend", lambda b: None)  # MuJoCo is already loaded with egl here
    with pytest.raises(RenderBackendError, match="glfw"):
        run_rollout_shard(job, str(tmp_path / "x.parquet"))
    assert built == []


def test_cli_reports_config_errors(tmp_path, cfg):
    cfg["rollouts"]["episodes_per_block"] = 0
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    res = subprocess.run(
        [sys.executable, "-m", "vlaprobe.cli", "check-config", "--config", str(path)],
        capture_output=True,
        text=True,
    )
    assert res.returncode == 2
    assert "rollouts.episodes_per_block: 0 is less than the minimum of 1" in res.stderr


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")


@pytest.mark.workflow
def test_paper_config_builds_the_full_dag_with_gpu_jobs(root, tmp_path):
    """config/paper.yaml validates and plans the paper's DAG on this CPU machine, without touching a model."""
    from smk import planned_jobs, smk

    from vlaprobe import config as c

    cfg = load_config(root / "config" / "paper.yaml")
    assert cfg["policy"]["name"] == "pi05" and c.policy_gpus(cfg) == 1 and c.online_gpus(cfg) == 1
    assert c.online_probe(cfg)["layer"] == "vlm_final" and c.online_env(cfg).endswith("vla.yaml")
    gpus, res = c.backbone_gpu_counts(cfg), c.backbone_resources(cfg)
    assert gpus["pi05"] == gpus["openvla"] == 1 and gpus["proprio"] == 0
    assert res["openvla"]["mem_mb"] > res["proprio"]["mem_mb"]
    job = c.online_params(cfg, "hard3", "s2", "push_the_plate_to_the_front_of_the_stove", "value")
    assert (job["K"], job["h"], job["server_seed"], job["episodes"]) == (16, 5, 2222, 50)
    from vlaprobe.policies import policy_option_names

    assert (
        set(job["policy_options"]) <= policy_option_names("pi05")
        and "chunk_size" not in job["policy_options"]
    )
    plan = planned_jobs(smk(root, tmp_path, "-n", "--configfile", str(root / "config" / "paper.yaml")).stdout)
    assert plan["rollout_shard"] == 140  # 1,400 trajectories: 10 tasks x 14 blocks x 10 episodes
    # hard-3 (3 tasks) and two follow-ups (1 task each), 3 servers x 3 strategies; K and temperature sweeps
    assert plan["online_episodes"] == 3 * 3 * 3 + 2 * 3 * 3 + 4 * 2 * 2
    assert plan["feature_shard_pi05"] == plan["goal_swap_shard_pi05"] == 140
    assert plan["probe_fit"] == 5 * 2 * sum(len(b.get("layers", [None])) for b in cfg["backbones"])


def test_learned_config_trains_the_policy_it_rolls_out(root):
    """config/learned.yaml: the policy and the learned_policy backbone read the DAG's checkpoint; demonstration
    shards are the scripted experts' at the demonstration temperature, with the rollouts' simulator."""
    from vlaprobe import config as c

    cfg = load_config(root / "config" / "learned.yaml")
    assert (
        c.trains_policy(cfg)
        and cfg["policy"]["checkpoint"] == c.learned_checkpoint() == "results/policies/learned/policy.pt"
    )
    assert c.backbone_entry(cfg, "learned")["checkpoint"] == c.learned_checkpoint()
    demo = c.demo_params(cfg, "libero_goal", "turn_on_the_stove", 1)
    rollout = c.rollout_params(cfg, "libero_goal", "turn_on_the_stove", 1)
    assert (demo["policy"], demo["policy_options"], demo["episodes_per_block"], demo["seed"]) == (
        "scripted_expert",
        {"temperature": 0.3},
        10,
        7,
    )
    assert (
        rollout["policy"] == "learned" and rollout["policy_options"]["checkpoint"] == c.learned_checkpoint()
    )
    same = ("cameras", "height", "width", "render_quality", "observation_timing", "max_steps", "settle_steps")
    assert {k: demo[k] for k in same} == {k: rollout[k] for k in same}
    assert c.learned_model_params(cfg)["depth"] == 3 and not c.trains_policy(
        load_config(root / "config" / "config.yaml")
    )
    with pytest.raises(ConfigError, match="block 2 out of range: learned.demos.blocks = 2"):
        c.demo_params(cfg, "libero_goal", "turn_on_the_stove", 2)
    bad = yaml.safe_load((root / "config" / "learned.yaml").read_text())
    bad["learned"]["model"]["image_layers"] = []
    with pytest.raises(ConfigError, match="learned.model.image_layers"):
        validate_config(bad)
    bad["learned"]["model"]["image_layers"] = ["head"]
    bad["backbones"][0]["layers"] = ["trunk.x"]
    with pytest.raises(ConfigError, match="layers must be 'input', 'final' or 'trunk.N'"):
        validate_config(bad)


@pytest.mark.workflow
def test_learned_config_plans_demos_training_and_the_jobs_that_read_the_checkpoint(root, tmp_path):
    """The learned DAG: 20 demonstration shards, their features, one training job, and an edge from it to
    every job that runs the policy or reads its layers."""
    import re

    from smk import planned_jobs, smk

    cfg = ["--configfile", str(root / "config" / "learned.yaml")]
    plan = planned_jobs(smk(root, tmp_path, "-n", *cfg).stdout)
    assert (
        plan["demo_rollout_shard"],
        plan["demo_feature_shard"],
        plan["train_policy"],
        plan["rollout_shard"],
    ) == (20, 20, 1, 20)
    dot = smk(root, tmp_path, "--rulegraph", *cfg).stdout
    names = dict(re.findall(r'(\d+)\[label = "([a-z_0-9]+)"', dot))
    after = {names[b] for a, b in re.findall(r"(\d+) -> (\d+)", dot) if names[a] == "train_policy"}
    assert {
        "rollout_shard",
        "online_episodes",
        "rescue_branches",
        "feature_shard_learned",
        "goal_swap_shard_learned",
    } <= after
    assert "feature_shard_efficientnet_lite0" not in after


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda c: c["policy"].update(chunk_size=20), "has no option 'chunk_size'"),
        (lambda c: c["policy"].update(temperature=0.0), "temperature must be > 0"),
        (lambda c: c["policy"].update(cameras=["robot0_eye_in_hand", "agentview"]), "must be sim.cameras"),
        (
            lambda c: c["backbones"][0].update(cameras=["agentview", "frontview"]),
            "every camera must be in sim.cameras",
        ),
        (
            lambda c: c["online"]["families"][0].update(perception_temperature=2.0),
            "has no option 'perception_temperature'",
        ),
    ],
)
def test_paper_config_refuses_what_a_vla_cannot_take(root, mutate, message):
    cfg = yaml.safe_load((root / "config" / "paper.yaml").read_text())
    mutate(cfg)
    with pytest.raises(ConfigError, match=message):
        validate_config(cfg)


def test_config_files_with_duplicate_keys_or_bad_yaml_are_refused(tiny_config, tmp_path, cfg):
    """PyYAML keeps the last of two equal keys silently: the loader refuses them, naming file and lines; a
    syntax error names its line; a sweep may reuse another family's seeds when it says so."""
    text = tiny_config.read_text()
    dup = tmp_path / "dup.yaml"
    dup.write_text(text + "\ntasks: [turn_on_the_stove]\n")
    with pytest.raises(
        ConfigError, match=r"dup.yaml: line \d+: key 'tasks' given twice in one mapping \(first on line \d+\)"
    ):
        load_config(dup)
    nested = tmp_path / "nested.yaml"
    nested.write_text(text.replace("servers: {s1: 1111, s2: 2222}", "servers: {s1: 1111, s1: 2222}"))
    with pytest.raises(ConfigError, match="key 's1' given twice"):
        load_config(nested)
    broken = tmp_path / "broken.yaml"
    broken.write_text("suite: libero_goal\ntasks: [a, b\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: not valid YAML \(line 3"):
        load_config(broken)
    sweep = copy.deepcopy(cfg)
    sweep["online"]["families"].append(
        {**cfg["online"]["families"][0], "name": "k4", "K": 4, "shares_servers_with": ["tiny"]}
    )
    validate_config(sweep)


def test_preflight_task_is_checked_before_any_job(tiny_config):
    from vlaprobe.config import ConfigError, load_yaml, validate_config

    cfg = load_yaml(tiny_config)
    cfg["preflight"] = {"enabled": True, "task": "turn_on_the_oven"}
    with pytest.raises(ConfigError, match="preflight.task: .*turn_on_the_oven"):
        validate_config(cfg)
    cfg["preflight"]["task"] = "turn_on_the_stove"
    assert validate_config(cfg)["preflight"]["episodes"] == 10


# Issue classes of bad input refused before any job, each with one line naming the key.
def _fam(c: dict) -> dict:
    return c["online"]["families"][0]


@pytest.mark.parametrize(
    "mutate, message",
    [
        # a list entry that names runs, given twice, would be counted twice
        (lambda c: c["probes"].update(seeds=[0, 0, 1]), "probes.seeds: [0, 0, 1] has non-unique elements"),
        (lambda c: c["probes"].update(targets=["value_mc", "value_mc"]), "probes.targets: "),
        (lambda c: c["probes"].update(splits=["demo", "demo"]), "probes.splits: "),
        (lambda c: c["probes"].update(backbones=["proprio", "proprio"]), "probes.backbones: "),
        (
            lambda c: c["goal_swap"].update(backbones=["minilm", "minilm"]),
            "goal_swap.backbones: ['minilm', 'minilm'] has non-unique elements",
        ),
        (
            lambda c: _fam(c).update(strategies=["greedy", "random", "greedy"]),
            "online.families[0].strategies: ",
        ),
        (
            lambda c: _fam(c).update(tasks=["turn_on_the_stove", "turn_on_the_stove"]),
            "online.families[0].tasks: ",
        ),
        (
            lambda c: c["online"]["diagnostic"].update(families=["tiny", "tiny"]),
            "online.diagnostic.families: ",
        ),
        (
            lambda c: c["backbones"][0].update(layers=["head", "blocks.10", "head"]),
            "backbones[efficientnet_lite0].layers: head listed twice",
        ),
        # settings a policy cannot honour
        (
            lambda c: _fam(c).update(h=25),
            "online.families[tiny].h: 25 actions per replan, but the policy's chunks "
            "have 10 (policy.chunk_size)",
        ),
        (lambda c: c["rollouts"].update(replan_every=11), "rollouts.replan_every: 11 actions per replan"),
        # numbers that are not finite, floats where integers are meant
        (
            lambda c: c.update(policy={"temperature": float("nan")}),
            "policy.temperature: nan is not a finite number",
        ),
        (lambda c: c["rollouts"].update(gamma=float("nan")), "rollouts.gamma: nan is not a finite number"),
        (
            lambda c: _fam(c).update(task_overrides={"turn_on_the_stove": {"temperature": float("inf")}}),
            "online.families[0].task_overrides.turn_on_the_stove.temperature: inf is not a finite number",
        ),
        (lambda c: c["rollouts"].update(blocks=2.0), "rollouts.blocks: 2.0 is not of type 'integer'"),
        (lambda c: _fam(c).update(K=2.0), "online.families[0].K: 2.0 is not of type 'integer'"),
        # seeds outside the scheme's range (int64 columns, SeedSequence's non-negative entropy)
        (
            lambda c: _fam(c).update(servers={"s1": 2**63}),
            "online.families[0].servers.s1: 9223372036854775808 is greater than the maximum",
        ),
        (
            lambda c: c["online"]["diagnostic"].update(seed=-1),
            "online.diagnostic.seed: -1 is less than the minimum",
        ),
        # cross-validation folds the config's groups cannot fill
        (
            lambda c: c["probes"].update(cv=3),
            "probes.cv: 3 folds, but the task split leaves 2 training task(s) of 3",
        ),
        (
            lambda c: c["rollouts"].update(episodes_per_block=1),
            "probes.splits: demo split: initial states of put_the_bowl_on_the_stove: 1 group(s)",
        ),
        # names that are path components
        (lambda c: _fam(c).update(servers={"s1\n": 1111}), "server name 's1\\n' is not path-safe"),
        (
            lambda c: _fam(c).update(servers={"s1": 1111, "S1": 2222}),
            "server names 's1' and 'S1' differ only in case",
        ),
        (lambda c: _fam(c).update(name="tiny\n"), "family name 'tiny\\n' is not path-safe"),
        (lambda c: c["backbones"][1].update(name="proprio\n"), "backbone name 'proprio\\n' is not path-safe"),
        (
            lambda c: c.update(controls={"min_gap": 1.5}),
            "controls.min_gap: 1.5 is greater than the maximum of 1",
        ),
        # backbone options: integers are integers, devices are devices, a baseline runs no model
        (
            lambda c: c["backbones"][2].update(dim=2.5),
            "option `dim` must be an integer in [1, 65536], got 2.5",
        ),
        (lambda c: c["backbones"][2].update(seed=1.7), "option `seed` must be an integer in [0, "),
        (
            lambda c: c["backbones"][2].update(seed="abc"),
            "'random_projection' (random_projection): option `seed`",
        ),
        (lambda c: c["backbones"][2].update(seed=-5), "got -5"),
        (lambda c: c["backbones"][2].update(dim=10**9), "got 1000000000"),
        (
            lambda c: c["backbones"][1].update(device="cuda"),
            "backbones[proprio].device: a proprio backbone runs",
        ),
        (lambda c: c["backbones"][0].update(device="banana"), "device: 'banana' is not a torch device"),
        (lambda c: _fam(c).update(servers={1: 1111}), "server name 1 is not a string (int)"),
        (lambda c: c.update(policy={"name": "pi05"}), "policy.model: policy 'pi05' needs a checkpoint"),
        (
            lambda c: c.update(preflight={"task": "fly_to_the_moon"}),
            "preflight.task: unknown task 'fly_to_the_moon'",
        ),
        (
            lambda c: c["probes"].update(alphas=[1.0, 1.0]),
            "probes.alphas: [1.0, 1.0] has non-unique elements",
        ),
        (lambda c: c.update(tasks=[]), "tasks: [] should be non-empty"),
        # lists that must name something, seeds that must stay apart, choices among one candidate
        (lambda c: c["probes"].update(targets=[]), "probes.targets: [] should be non-empty"),
        (lambda c: c["probes"].update(splits=[]), "probes.splits: [] should be non-empty"),
        (lambda c: _fam(c).update(strategies=[]), "online.families[0].strategies: [] should be non-empty"),
        (
            lambda c: c["online"]["diagnostic"].update(points=[]),
            "online.diagnostic.points: [] should be non-empty",
        ),
        (
            lambda c: c["rollouts"].update(seed=1111),
            "rollouts.seed: 1111 is also online.families[tiny].servers.s1",
        ),
        (lambda c: c["online"]["diagnostic"].update(seed=2222), "online.diagnostic.seed: 2222 is also"),
        (
            lambda c: _fam(c)["screening"].update(seed=1111),
            "screening.seed: 1111 is also online.families[tiny]",
        ),
        (lambda c: _fam(c).update(K=1), "online.families[tiny].K: 1 candidate: random, value would choose"),
        (lambda c: _fam(c).update(shares_servers_with=["tiny"]), "shares_servers_with: the family itself"),
        (
            lambda c: _fam(c)["design"].update(secondary=["random-value"]),
            "contrast 'random-value' tests the pair",
        ),
        (
            lambda c: _fam(c).update(design={"alternative": "greater"}),
            "design.alternative: a design without a primary",
        ),
        (
            lambda c: c.update(policy={"name": "learned", "checkpoint": "/nonexistent/policy.pt"}),
            "policy.checkpoint: no learned-policy checkpoint at '/nonexistent/policy.pt'",
        ),
        (lambda c: c["online"]["diagnostic"].update(mixed_replans=0), "online.diagnostic.mixed_replans: 0"),
        (
            lambda c: c["online"]["diagnostic"].update(budget_branches=2.5),
            "online.diagnostic.budget_branches",
        ),
    ],
)
def test_hostile_values_are_refused_in_one_line_naming_the_key(cfg, mutate, message):
    bad = copy.deepcopy(cfg)
    mutate(bad)
    with pytest.raises(ConfigError) as err:
        validate_config(bad)
    assert message in str(err.value) and "\n" not in str(err.value).strip(), str(err.value)


def test_a_learned_policy_bounds_its_replans_by_its_chunk(root):
    cfg = yaml.safe_load((root / "config" / "learned.yaml").read_text())
    cfg["online"]["families"][0]["h"] = cfg["learned"]["model"]["chunk_size"] + 1
    with pytest.raises(
        ConfigError,
        match=r"h: \d+ actions per replan, but the policy's chunks have \d+ "
        r"\(learned.model.chunk_size\)",
    ):
        validate_config(cfg)


def test_a_chunk_shorter_than_a_replan_fails_where_it_is_cut():
    """Past the config (a checkpoint not on this machine at validation time), the cut itself refuses."""
    import numpy as np

    from vlaprobe.policies import chunk_prefix

    assert chunk_prefix(np.ones((10, 7)), 5).shape == (5, 7)
    with pytest.raises(ValueError, match="a chunk of 10 action"):
        chunk_prefix(np.ones((10, 7)), 25)


def test_the_effective_config_is_the_given_file_alone(root, tmp_path):
    """``workflow_config`` (what the Snakefile calls): a given file is not layered over config/config.yaml; the
    default file only where none is given; --config values over either; the hash is of the result."""
    from vlaprobe.config import policy_options, workflow_config

    default = root / "config" / "config.yaml"
    paper, source = workflow_config([root / "config" / "paper.yaml"], {}, default)
    assert policy_options(paper, "turn_on_the_stove")["temperature"] == 1.0
    assert paper == load_config(root / "config" / "paper.yaml") and source["files"][-1].endswith("paper.yaml")
    plain, src = workflow_config([], {}, default)
    assert plain == load_config(default) and policy_options(plain, "turn_on_the_stove")["temperature"] == 3.0
    over, osrc = workflow_config([], {"rollouts": {"blocks": "1"}}, default)  # as Snakemake reads --config
    assert over["rollouts"]["blocks"] == 1 and over["rollouts"]["episodes_per_block"] == 5
    assert len({source["sha"], src["sha"], osrc["sha"]}) == 3
    (tmp_path / "suite.yaml").write_text("suite: libero_goal\n")
    with pytest.raises(ConfigError, match="'tasks' is a required property"):
        workflow_config([tmp_path / "suite.yaml"], {}, default)


@pytest.mark.parametrize(
    "design, message",
    [
        ({"primary": "value-oracle"}, "contrast 'value-oracle' must be of two different strategies"),
        ({"primary": "value-value"}, "contrast 'value-value' must be of two different strategies"),
        (
            {"secondary": ["value-greedy"]},
            "design.secondary: a design without a primary contrast declares nothing",
        ),
        (
            {"primary": "value-random", "secondary": ["value-random"]},
            "'value-random' is the primary contrast",
        ),
        ({"primary": "value random"}, "does not match"),
    ],
)
def test_a_declared_design_is_checked_against_its_family(cfg, design, message):
    bad = copy.deepcopy(cfg)
    bad["online"]["families"][0]["design"] = design
    with pytest.raises(ConfigError, match=re.escape(message) if "'" in message else message):
        validate_config(bad)


def test_family_names_that_are_result_directories_are_refused(cfg):
    bad = copy.deepcopy(cfg)
    bad["online"]["families"][0]["name"] = "screening"
    with pytest.raises(ConfigError, match="'screening' names a directory of results/online/"):
        validate_config(bad)


def test_yaml_merge_keys_are_read_as_yaml_reads_them(tmp_path, tiny_config):
    """`<<: *anchor` merges a mapping (its keys may be overridden); duplicated explicit keys are still refused."""
    from vlaprobe.config import load_yaml

    path = tmp_path / "merge.yaml"
    text = tiny_config.read_text().replace(
        "suite: libero_goal", "suite: libero_goal\n_defaults: &b {temperature: 2.0}"
    )
    path.write_text(text + "\npolicy: {<<: *b, chunk_size: 10}\n")
    data = load_yaml(path)
    assert data["policy"] == {"temperature": 2.0, "chunk_size": 10}


def test_a_grown_diagnostic_asks_its_jobs_to_stop_at_its_target_or_budget(cfg):
    """Growth settings reach the rescue-branch job only where asked for (the default sample's settings, and
    so its artifacts' identity, are as before), and a grown sample's jobs declare the runtime it needs."""
    from vlaprobe.config import diagnostic_params, rescue_runtime

    plain = diagnostic_params(validate_config(cfg), "tiny", "turn_on_the_stove")
    assert "min_mixed" not in plain and "max_branches" not in plain and plain["n_init"] == 1
    grown = copy.deepcopy(cfg)
    grown["online"]["diagnostic"].update(states=120, mixed_replans=40, budget_branches=5000)
    g = validate_config(grown)
    job = diagnostic_params(g, "tiny", "turn_on_the_stove")
    assert (job["n_init"], job["min_mixed"], job["max_branches"]) == (120, 40, 5000)
    assert rescue_runtime(validate_config(cfg)) == 240 and rescue_runtime(g) == 600
