"""Shared fixtures: repository paths, the tiny config, and one real LIBERO env per task per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "data" / "tiny.yaml"

_ENVS: dict[tuple, object] = {}

# Test tiers (markers, registered in pyproject.toml): ``workflow`` runs Snakemake (the tiny DAG and what reads
# it, dry runs of the paper config, kill-and-resume runs), ``slurm`` submits to a real SLURM, ``vla`` needs the
# vla extra, ``sim`` steps the real LIBERO simulator, ``unit`` needs neither; ``fast`` is every test outside
# workflow, slurm and vla: `pytest -m fast` is the developer's tier, and `.ci/run` runs it first.
SIM_MODULES = {"test_sim", "test_snapshot", "test_experts", "test_rollouts"}
SIM_FIXTURES = {"env_factory", "rollout"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1]
        if "tiny_run" in item.fixturenames:
            item.add_marker(pytest.mark.workflow)
        if (
            "tiny_run" in item.fixturenames or module == "test_slurm"
        ):  # the SLURM test asks for it at run time
            # one xdist worker runs every reader of the tiny run (`-n 2 --dist loadgroup`), so it is run once
            item.add_marker(pytest.mark.xdist_group("tiny_run"))
        if module == "test_slurm":
            item.add_marker(pytest.mark.slurm)
        if module in {"test_vla", "test_lerobot_dataset"}:
            item.add_marker(pytest.mark.vla)
        slow = {m.name for m in item.iter_markers()} & {"workflow", "slurm", "vla"}
        if module in SIM_MODULES or SIM_FIXTURES & set(item.fixturenames):
            item.add_marker(pytest.mark.sim)
        elif not slow:
            item.add_marker(pytest.mark.unit)
        if not slow:
            item.add_marker(pytest.mark.fast)
    # The SLURM test first: it builds the tiny run while its own cluster run goes on (stable: the rest keep
    # their order)
    items.sort(key=lambda item: item.module.__name__.rsplit(".", 1)[-1] != "test_slurm")


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


@pytest.fixture(scope="session")
def tiny_config() -> Path:
    return TINY


@pytest.fixture(scope="session")
def tiny_run(tiny_config, tmp_path_factory) -> Path:
    """The whole DAG of the tiny config, run once locally (`snakemake --cores 2`): its work directory.
    Shared by the workflow, report and SLURM tests, which read (never write) its results."""
    from smk import smk

    workdir = tmp_path_factory.mktemp("tiny_run")
    smk(ROOT, workdir, "--cores", "2", "--configfile", str(tiny_config))
    return workdir


@pytest.fixture(scope="session")
def env_factory():
    """Build real LIBERO envs once per (task, cameras, size) for the whole session (building costs ~6 s)."""
    from vlaprobe.sim import make_env

    def get(task: str, cameras=("agentview",), height=64, width=64, max_steps=None, render_quality="libero"):
        key = (task, tuple(cameras), height, width, max_steps, render_quality)
        if key not in _ENVS:
            _ENVS[key] = make_env(
                "libero_goal",
                task,
                cameras,
                height,
                width,
                max_steps=max_steps,
                render_quality=render_quality,
            )
        return _ENVS[key]

    yield get
    for env in _ENVS.values():
        env.close()
    _ENVS.clear()


@pytest.fixture(scope="session")
def rollout(tiny_config, tmp_path_factory):
    """A real rollout shard (drawer task, tiny config cut to 12 steps), shared by the feature tests."""
    from vlaprobe.config import load_config, rollout_params
    from vlaprobe.rollouts import RolloutJob, run_rollout_shard

    settings = rollout_params(
        load_config(tiny_config), "libero_goal", "open_the_middle_drawer_of_the_cabinet", 0
    )
    job = RolloutJob(**{**settings, "max_steps": 12})
    out = tmp_path_factory.mktemp("rollout") / "block0.parquet"
    run_rollout_shard(job, str(out))
    return out
