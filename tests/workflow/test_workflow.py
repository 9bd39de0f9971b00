"""The Snakemake DAG: the tiny config runs end to end, reruns only what changed; lint and format stay clean."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest
import yaml
from smk import planned_jobs, smk

from vlaprobe.storage.contracts import check_feature_shard, check_rollout_table

pytestmark = pytest.mark.workflow  # the module's tier: runs Snakemake


def test_tiny_config_runs_the_whole_dag(root, tiny_config, tiny_run):
    tmp_path = tiny_run
    cfg = yaml.safe_load(tiny_config.read_text())
    shards = sorted((tmp_path / "results" / "rollouts" / "libero_goal").glob("*/block*.parquet"))
    assert [s.parent.name for s in shards] == sorted(cfg["tasks"])
    for s in shards:
        check_rollout_table(s)
    for backbone, layer in (
        ("proprio", "features"),
        ("random_projection", "features"),
        ("efficientnet_lite0", "head"),
        ("efficientnet_lite0", "blocks.10"),
    ):
        for s in shards:
            check_feature_shard(
                tmp_path / "results" / "features" / backbone / layer / "libero_goal" / s.parent.name / s.name,
                s,
            )
    summary = pl.read_csv(tmp_path / "results" / "rollouts" / "summary.csv")
    assert summary["episodes"].to_list() == [2, 2, 2]
    logs = list((tmp_path / "results" / "logs" / "rollouts").rglob("block0.log"))
    assert len(logs) == 3 and all("successes so far" in p.read_text() for p in logs)
    check_tables(tmp_path / "results", cfg)
    check_identities(tmp_path / "results", tiny_config)
    # Every job left its benchmark file.
    bench = {p.name for p in (tmp_path / "results" / "benchmarks").rglob("*.tsv")}
    assert {"summary.tsv", "report_summary.tsv", "online_tables.tsv", "representation_table.tsv"} <= bench


def check_identities(results: Path, tiny_config: Path) -> None:
    """Every artifact of the run records what it is and the hash of the config section its job used."""
    import pyarrow.parquet as pq

    from vlaprobe.config import load_config, rollout_params
    from vlaprobe.probes import load_probe
    from vlaprobe.rollouts import RolloutJob
    from vlaprobe.storage.identity import config_sha, identity_of

    cfg = load_config(tiny_config)
    shard = results / "rollouts" / "libero_goal" / "turn_on_the_stove" / "block0.parquet"
    job = RolloutJob(**rollout_params(cfg, "libero_goal", "turn_on_the_stove", 0))
    assert identity_of(pq.read_schema(shard).metadata)["config_sha"] == job.config_sha()
    feat = identity_of(
        pq.read_schema(
            results
            / "features"
            / "proprio"
            / "features"
            / "libero_goal"
            / "turn_on_the_stove"
            / "block0.parquet"
        ).metadata
    )
    assert (feat["backbone"], feat["layer"], feat["stage"], feat["rollout"]["config_sha"]) == (
        "proprio",
        "features",
        "features",
        job.config_sha(),
    )
    probe = load_probe(
        str(results / "probes" / "goal_rp" / "features" / "value_mc" / "demo" / "seed0" / "probe.npz")
    )
    assert {k: probe.identity[k] for k in ("backbone", "layer", "target", "split", "seed", "gamma")} == {
        "backbone": "goal_rp",
        "layer": "features",
        "target": "value_mc",
        "split": "demo",
        "seed": 0,
        "gamma": 0.99,
    }
    episodes = pl.read_parquet(results / "online" / "tiny" / "s1" / "turn_on_the_stove" / "value.parquet")
    greedy = pl.read_parquet(results / "online" / "tiny" / "s1" / "turn_on_the_stove" / "greedy.parquet")
    assert episodes["probe_sha"].to_list() == [config_sha(probe.identity)] * episodes.height
    assert greedy["probe_sha"].null_count() == greedy.height and greedy["config_sha"].n_unique() == 1
    summary = (results / "report" / "summary.md").read_text()
    assert "tiny.yaml (effective config sha " in summary and "tasks | put_the_bowl_on_the_stove" in summary


def test_noop_rerun_and_one_seed_change(root, tiny_config, tiny_run, tmp_path):
    again = smk(root, tiny_run, "-n", "--cores", "2", "--configfile", str(tiny_config))
    assert "Nothing to be done" in again.stdout + again.stderr
    # One probe seed changed: only that seed's probes and the tables and plots above them are planned.
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["probes"]["seeds"] = [0, 5]
    changed = tmp_path / "changed.yaml"
    changed.write_text(yaml.safe_dump(cfg))
    plan = planned_jobs(smk(root, tiny_run, "-n", "--cores", "2", "--configfile", str(changed)).stdout)
    layers = {b["name"]: len(b.get("layers", [None])) for b in cfg["backbones"]}
    n_probes = sum(layers[b] for b in cfg["probes"]["backbones"]) * 2  # demo and task splits
    assert plan == {
        "probe_fit": n_probes,
        "representation_table": 1,
        "matched_pair_table": 1,
        "goal_swap_scores": 2,
        "goal_swap_tables": 1,
        "plot_representation": 1,
        "plot_probe_layers": 1,
        "plot_matched_pairs": 1,
        "plot_goal_swap": 1,
        "report_summary": 1,
        "all": 1,
    }  # online uses probe seed 0: untouched


def check_tables(results: Path, cfg: dict) -> None:
    """Every table exists in three formats and its numbers trace back to the probe files."""
    import json

    import numpy as np

    for name in ("representation", "matched_pairs", "goal_swap", "goal_swap_tasks"):
        for ext in ("csv", "md", "tex"):
            assert (results / "tables" / f"{name}.{ext}").stat().st_size > 0
    rep = pl.read_csv(results / "tables" / "representation.csv")
    assert sorted(rep["family"]) == sorted(cfg["probes"]["backbones"])
    row = rep.filter(pl.col("family") == "proprio").row(0, named=True)
    r2s = [
        json.loads(
            (
                results
                / "probes"
                / "proprio"
                / "features"
                / "value_mc"
                / "demo"
                / f"seed{s}"
                / "metrics.json"
            ).read_text()
        )["r2"]
        for s in cfg["probes"]["seeds"]
    ]
    assert np.isclose(row["demo_r2"], np.mean(r2s))
    pairs = pl.read_csv(results / "tables" / "matched_pairs.csv")
    assert pairs["scope"][0] == "overall" and int(pairs["pairs_or_runs"][0].split()[0]) > 0
    swap = pl.read_csv(results / "tables" / "goal_swap.csv")
    vision = swap.filter(pl.col("backbone") == "random_projection")
    assert vision.height > 0 and (vision["score_delta"] == 0).all() and (vision["feature_l2"] == 0).all()
    assert (swap.filter(pl.col("backbone") == "goal_rp")["feature_l2"] > 0).all()
    for name in ("online", "online_compute", "online_regime"):
        assert (results / "tables" / f"{name}.md").stat().st_size > 0
    strategies = pl.read_csv(results / "online" / "strategies.csv")
    fam = cfg["online"]["families"][0]
    per_task = strategies.filter(pl.col("task") != "all")
    assert sorted(per_task["strategy"]) == sorted(fam["strategies"])
    assert (per_task["episodes"] == len(fam["servers"])).all()
    episodes = pl.concat(
        [
            pl.read_parquet(p)
            for p in (results / "online").rglob("*.parquet")
            if not p.name.endswith(".replans.parquet")
            and not {"diagnostic", "rescue", "screening"} & set(p.parts)
        ]
    )
    assert episodes.height == len(fam["servers"]) * len(fam["strategies"])
    # power before compute: the family's screening (paired greedy/random units) and what its units can detect
    screen = pl.read_parquet(results / "online" / "screening" / fam["name"] / f"{fam['tasks'][0]}.parquet")
    assert screen.height == 2 * fam["screening"]["units"] and set(screen["strategy"]) == {"greedy", "random"}
    power = pl.read_csv(results / "tables" / "online_power.csv")
    row = power.filter(pl.col("task") == fam["tasks"][0]).row(0, named=True)
    assert (row["units"], row["screened"]) == (len(fam["servers"]), fam["screening"]["units"])
    assert "mde_value_random_pts" in pl.read_csv(results / "tables" / "online.csv").columns
    # the declared design: written with its hash, recorded by every episode table, its contrasts marked
    design = json.loads((results / "online" / fam["name"] / "design.json").read_text())
    assert design["primary"] == fam["design"]["primary"] and len(design["design_sha"]) == 16
    import pyarrow.parquet as pq

    from vlaprobe.storage.identity import identity_of

    for path in (results / "online" / fam["name"]).glob("*/*/*.parquet"):
        if not path.name.endswith(".replans.parquet"):
            assert identity_of(pq.read_schema(path).metadata)["design_sha"] == design["design_sha"], path
    roles = pl.read_csv(results / "online" / "contrasts.csv").filter(pl.col("task") == "all")
    assert dict(zip(roles["a"] + "-" + roles["b"], roles["role"])) == {
        "value-random": "primary",
        "value-greedy": "secondary",
    }
    table3 = pl.read_csv(results / "tables" / "online.csv")
    assert table3["primary"][0] == "value-random (greater)" and table3["p_primary"].null_count() == 0
    # the scorer diagnostic: one scored rescue table per task of the diagnosed family
    diag = pl.read_parquet(results / "online" / "diagnostic" / fam["name"] / f"{fam['tasks'][0]}.parquet")
    assert diag["init_index"].n_unique() == cfg["online"]["diagnostic"]["states"]
    branched = diag.filter(pl.col("rescued").is_not_null())
    assert (branched["outcomes"].list.len() == fam["K"]).all() and (
        branched["scores"].list.len() == fam["K"]
    ).all()
    assert (branched["rescued"] == branched["outcomes"].list.sum()).all()
    # ... from its probe-free branch job, whose stored ends it scored: one per branch
    ends = pl.read_parquet(results / "online" / "rescue" / fam["name"] / f"{fam['tasks'][0]}.ends.parquet")
    assert ends.height == branched["K"].sum() and ends["image"].null_count() == 0


def test_bad_config_fails_at_parse_time(root, tiny_config, tmp_path):
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["tasks"] = ["turn_on_the_oven"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    res = smk(root, tmp_path, "-n", "--cores", "1", "--configfile", str(bad), check=False)
    assert res.returncode != 0
    assert "unknown task 'turn_on_the_oven'" in res.stdout + res.stderr
    dup = tmp_path / "dup.yaml"  # Snakemake's own YAML reading would keep the second `tasks:` silently
    dup.write_text(tiny_config.read_text() + "\ntasks: [turn_on_the_stove]\n")
    res = smk(root, tmp_path, "-n", "--cores", "1", "--configfile", str(dup), check=False)
    assert res.returncode != 0 and "key 'tasks' given twice" in res.stdout + res.stderr


def test_a_configfile_is_the_whole_config_at_the_repository_root(root, tmp_path):
    """Run where users run it, at the repository root beside config/config.yaml (no --directory): a
    --configfile is the whole config, never layered over the default one."""
    from smk import SNAKEMAKE

    from vlaprobe.cli import main
    from vlaprobe.config import policy_options, workflow_config

    def dry(*args):
        res = subprocess.run(
            [*SNAKEMAKE, "-n", "--nolock", "--cores", "1", *args], capture_output=True, text=True, cwd=root
        )
        return res.returncode, res.stdout + res.stderr

    rc, out = dry("--configfile", "tests/data/tiny.yaml")
    assert rc == 0, out
    assert planned_jobs(out)["online_episodes"] == 6 and "online/hard3" not in out  # the tiny family alone
    suite_only = tmp_path / "suite.yaml"
    suite_only.write_text("suite: libero_goal\n")
    rc, out = dry("--configfile", str(suite_only))
    assert main(["check-config", "--config", str(suite_only)]) == 2
    assert rc != 0 and "(top level): 'tasks' is a required property" in out
    rc, out = dry("--configfile", "config/paper.yaml")
    paper, source = workflow_config([root / "config" / "paper.yaml"])
    assert rc == 0 and f"config/paper.yaml (effective config sha {source['sha']})" in out, out[-2000:]
    assert policy_options(paper, "turn_on_the_stove")["temperature"] == 1.0
    rc, out = dry()  # no --configfile: the workflow's own default, alone
    assert (
        rc == 0
        and f"(effective config sha {workflow_config([root / 'config' / 'config.yaml'])[1]['sha']})" in out
    )


def test_lint_is_clean(root, tmp_path):
    res = smk(root, root, "--lint", check=False)
    assert res.returncode == 0, res.stdout + res.stderr


def test_snakefmt_is_clean(root):
    exe = shutil.which("snakefmt") or str(Path(sys.executable).parent / "snakefmt")
    res = subprocess.run(
        [exe, "--check", "Snakefile", "workflow/rules"], capture_output=True, text=True, cwd=root
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_preflight_gates_the_policy_jobs_and_passes_a_policy_that_succeeds(root, tiny_config, tmp_path):
    """With the preflight on, every rollout, online and diagnostic job waits for it (dry run); through the rule,
    the scripted expert passes it and its file records each greedy episode."""
    import json
    import re

    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["preflight"] = {"enabled": True, "task": "turn_on_the_stove", "episodes": 2, "min_success": 0.5}
    path = tmp_path / "preflight.yaml"
    path.write_text(yaml.safe_dump(cfg))
    plain = planned_jobs(smk(root, tmp_path, "-n", "--cores", "1", "--configfile", str(tiny_config)).stdout)
    dry = smk(root, tmp_path, "-n", "--cores", "1", "--configfile", str(path)).stdout
    assert planned_jobs(dry) == {**plain, "policy_preflight": 1}
    jobs = re.split(r"\n\s*rule ", dry)
    for rule in ("rollout_shard", "online_episodes", "rescue_branches", "report_summary"):
        mine = [j for j in jobs if j.startswith(rule + ":")]
        assert mine and all("results/preflight/policy.json" in j.split("output:")[0] for j in mine), rule
    smk(root, tmp_path, "results/preflight/policy.json", "--cores", "1", "--configfile", str(path))
    result = json.loads((tmp_path / "results/preflight/policy.json").read_text())
    assert result["passed"] and result["task"] == "turn_on_the_stove" and len(result["outcomes"]) == 2
    assert result["successes"] == sum(result["outcomes"]) >= 1


def test_branch_workers_through_the_rule_reproduce_the_serial_job(root, tiny_config, tiny_run, tmp_path):
    """online.branch_workers: 2 through Snakemake's own script runner (whose main script the workers must not
    re-run): the value job, forced to rerun, writes the serial run's episodes and replans."""
    work = tmp_path / "run"
    shutil.copytree(tiny_run, work, symlinks=True)
    target = "results/online/tiny/s1/turn_on_the_stove/value"
    timing = ["wall_s", "policy_s", "sim_s", "render_s", "features_s", "scoring_s"]
    before = (
        pl.read_parquet(work / f"{target}.parquet").drop(timing),
        pl.read_parquet(work / f"{target}.replans.parquet"),
    )
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["online"]["branch_workers"] = 2
    path = tmp_path / "workers.yaml"
    path.write_text(yaml.safe_dump(cfg))
    smk(
        root,
        work,
        f"{target}.parquet",
        "--forcerun",
        "online_episodes",
        "--cores",
        "2",
        "--configfile",
        str(path),
        timeout=600,
    )
    assert (
        "branch pool: 1 worker processes"
        in (work / "results/logs/online/tiny/s1/turn_on_the_stove/value.log").read_text()
    )
    after = (
        pl.read_parquet(work / f"{target}.parquet").drop(timing),
        pl.read_parquet(work / f"{target}.replans.parquet"),
    )
    assert after[0].equals(before[0]) and after[1].equals(before[1])
