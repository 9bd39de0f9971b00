"""The Snakemake DAG: the tiny config runs the rollout rule end to end; lint and format stay clean."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import polars as pl
import yaml

from vlaprobe.contracts import check_feature_shard, check_rollout_table

SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def smk(root: Path, workdir: Path, *args: str, check: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run([*SNAKEMAKE, "-s", str(root / "Snakefile"), "--directory", str(workdir), *args],
                         capture_output=True, text=True, cwd=root, env=dict(os.environ))
    if check and res.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed:\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return res


def test_tiny_config_runs_the_rollout_rule(root, tiny_config, tmp_path):
    smk(root, tmp_path, "--cores", "2", "--configfile", str(tiny_config))
    cfg = yaml.safe_load(tiny_config.read_text())
    shards = sorted((tmp_path / "results" / "rollouts" / "libero_goal").glob("*/block*.parquet"))
    assert [s.parent.name for s in shards] == sorted(cfg["tasks"])
    for s in shards:
        check_rollout_table(s)
    for backbone, layer in (("proprio", "features"), ("random_projection", "features"),
                            ("efficientnet_lite0", "head")):
        for s in shards:
            check_feature_shard(
                tmp_path / "results" / "features" / backbone / layer / "libero_goal" / s.parent.name / s.name, s
            )
    summary = pl.read_csv(tmp_path / "results" / "rollouts" / "summary.csv")
    assert summary["episodes"].to_list() == [2, 2]
    logs = list((tmp_path / "results" / "logs" / "rollouts").rglob("block0.log"))
    assert len(logs) == 2 and all("successes so far" in p.read_text() for p in logs)
    again = smk(root, tmp_path, "-n", "--cores", "2", "--configfile", str(tiny_config))
    assert "Nothing to be done" in again.stdout + again.stderr


def test_bad_config_fails_at_parse_time(root, tiny_config, tmp_path):
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["tasks"] = ["turn_on_the_oven"]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(cfg))
    res = smk(root, tmp_path, "-n", "--cores", "1", "--configfile", str(bad), check=False)
    assert res.returncode != 0
    assert "unknown task 'turn_on_the_oven'" in res.stdout + res.stderr


def test_lint_is_clean(root, tmp_path):
    res = smk(root, root, "--lint", check=False)
    assert res.returncode == 0, res.stdout + res.stderr


def test_snakefmt_is_clean(root):
    exe = shutil.which("snakefmt") or str(Path(sys.executable).parent / "snakefmt")
    res = subprocess.run([exe, "--check", "Snakefile", "workflow/rules"], capture_output=True, text=True, cwd=root)
    assert res.returncode == 0, res.stdout + res.stderr
