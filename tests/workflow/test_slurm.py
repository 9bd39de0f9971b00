"""The tiny config submitted to a real single-node SLURM (tools/slurm_local.sh) equals the local run.

Needs root and Debian's slurm packages (`tools/slurm_local.sh install`); skipped without them, except where
VLAPROBE_REQUIRE_SLURM=1 (CI) turns the skip into a failure.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import shutil
import signal
import subprocess
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from smk import smk_command

pytestmark = pytest.mark.slurm  # the module's tier: submits to a real single-node SLURM

REQUIRED = os.environ.get("VLAPROBE_REQUIRE_SLURM") == "1"


def is_timing(name: str) -> bool:
    """Columns and keys that hold wall times, which no two runs share."""
    return name.endswith("_s") or "wall" in name or name == "extra_min_per_extra_success"


SKIP_DIRS = {"logs", "benchmarks", "plots", "report"}
# Tables whose text cells embed wall times; their numbers are compared through online/strategies.csv.
SKIP_FILES = {"online_compute.csv"}


@pytest.fixture(scope="module")
def slurm_cluster(root, tmp_path_factory):
    missing = [
        exe for exe in ("slurmctld", "slurmd", "munged", "sbatch", "squeue") if shutil.which(exe) is None
    ]
    why = None
    if missing:
        why = f"SLURM not installed ({', '.join(missing)} missing): run `sudo tools/slurm_local.sh install`"
    elif os.geteuid() != 0:
        why = "the local SLURM test starts daemons and needs root"
    elif importlib.util.find_spec("snakemake_executor_plugin_slurm") is None:
        why = "snakemake-executor-plugin-slurm missing: pip install -e '.[slurm]'"
    if why:
        if REQUIRED:
            pytest.fail(f"VLAPROBE_REQUIRE_SLURM=1 but {why}")
        pytest.skip(why)
    state = tmp_path_factory.mktemp("slurm_state")
    script = str(root / "tools" / "slurm_local.sh")
    subprocess.run(["bash", script, "start", str(state)], check=True, timeout=120)
    try:
        yield state
    finally:
        subprocess.run(["scancel", "--user", "root"], check=False)
        subprocess.run(["bash", script, "stop", str(state)], check=False, timeout=60)


def comparable(path: Path):
    """A result file's content without its timing columns, as something ``==`` compares."""
    if path.suffix in (".parquet", ".csv"):
        df = pl.read_parquet(path) if path.suffix == ".parquet" else pl.read_csv(path)
        return df.drop([c for c in df.columns if is_timing(c)])
    if path.suffix == ".json":
        return {k: v for k, v in json.loads(path.read_text()).items() if not is_timing(k)}
    if path.suffix == ".npz":
        with np.load(path) as z:
            return {k: z[k].tolist() for k in z.files}
    return None  # md/tex render the same numbers as the csv beside them


def slurm_targets(cfg: dict) -> list[str]:
    """A slice of the tiny DAG with every kind of cluster job (the whole DAG costs ~10 minutes on two cores
    under SLURM, mostly Snakemake's start-up inside every job): the rollouts, one backbone's feature and
    goal-swap shards (a two-member group per rollout shard), the primary probe's seed sweep (one group),
    every online seed block (one group each), and the local rules above them."""
    tasks = cfg["tasks"]
    return ["results/tables/online.csv", "results/tables/matched_pairs.csv"] + [
        f"results/goal_swap/goal_rp/features/libero_goal/{t}/block0.parquet" for t in tasks
    ]


def stop_process_group(proc: subprocess.Popen) -> None:
    """End a snakemake still running (a failed or timed-out test) with its local jobs: SIGTERM to its
    process group lets it stop them; SIGKILL after 30 s. (The module fixture cancels its SLURM jobs.)"""
    if proc.poll() is not None:
        return
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def test_tiny_dag_on_slurm_equals_the_local_run(root, tiny_config, slurm_cluster, tmp_path, request):
    import yaml

    cfg = yaml.safe_load(tiny_config.read_text())
    log_path = tmp_path / "snakemake.log"
    with open(log_path, "w") as log_file:
        proc = subprocess.Popen(
            smk_command(
                root,
                tmp_path,
                "--profile",
                "profiles/slurm",
                "--configfile",
                str(tiny_config),
                # the node: 2 CPUs; no accounting database (docs: cluster)
                "--cores",
                "2",
                "--resources",
                "mem_mb=12000",
                "--slurm-status-command",
                "squeue",
                "--slurm-no-account",
                "--slurm-init-seconds-before-status-checks",
                "2",
                *slurm_targets(cfg),
            ),
            cwd=root,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        try:
            # The local run of the same config, beside the cluster's (whose snakemake mostly waits on status
            # checks): this test comes first among the tiny run's readers (conftest), so it builds it.
            tiny_run = request.getfixturevalue("tiny_run")
            returncode = proc.wait(timeout=900)
        except subprocess.TimeoutExpired:
            returncode = None
        finally:
            stop_process_group(proc)
    log = log_path.read_text()
    assert returncode is not None, "the cluster run took over 900 s:\n" + log[-6000:]
    assert returncode == 0, log[-6000:]
    # Every compute job went to SLURM, grouped: one submission per rollout shard's features, per probe
    # seed sweep, per online seed block and per screened family; nothing submitted one by one but the
    # rollouts and each sentence backbone's one instruction-embedding job of the suite. (The executor
    # deletes the logs of successful jobs; their names stay in its own log.)
    submitted = re.findall(r"submitted with SLURM jobid \d+ \(log: \S*/slurm_logs/([^/]+)/", log)
    singles = {n for n in submitted if n.startswith("rule_")}
    texts = [f"rule_instruction_embeddings_{b['name']}" for b in cfg["backbones"] if b["kind"] == "minilm"]
    assert texts and singles == {"rule_rollout_shard", *texts}, submitted
    groups = sorted(n.split("_")[1] for n in submitted if n.startswith("group_"))
    n_servers = len(cfg["online"]["families"][0]["servers"])
    screened = [f for f in cfg["online"]["families"] if f.get("screening", {}).get("units", 0) > 0]
    assert screened, "the tiny config screens a family"
    expected = (
        ["features"] * len(cfg["tasks"]) + ["online"] * n_servers + ["probes"] + ["screening"] * len(screened)
    )
    assert groups == expected, submitted
    assert len(submitted) == len(cfg["tasks"]) + len(texts) + len(groups)

    local, remote = tiny_run / "results", tmp_path / "results"
    compared = 0
    for path in sorted(remote.rglob("*")):
        rel = path.relative_to(remote)
        if (
            not path.is_file()
            or rel.parts[0] in SKIP_DIRS
            or ".journal" in str(rel)
            or rel.name in SKIP_FILES
        ):
            continue
        a, b = comparable(local / rel), comparable(path)
        if a is None:
            continue
        assert a.equals(b) if isinstance(a, pl.DataFrame) else a == b, f"{rel} differs from the local run"
        compared += 1
    assert compared >= 30
    for target in slurm_targets(cfg):
        assert (remote.parent / target).exists()
