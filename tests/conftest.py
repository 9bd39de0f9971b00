"""Shared fixtures: repository paths, the tiny config, and one real LIBERO env per task per session."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests" / "data" / "tiny.yaml"

_ENVS: dict[tuple, object] = {}

# Test tiers (markers, registered in pyproject.toml). Every test module declares its tier with ``pytestmark``
# (``unit``: no simulator, no Snakemake run; ``sim``: steps the real LIBERO simulator; ``workflow``: runs
# Snakemake; ``slurm``: submits to a real SLURM; ``vla``: needs the vla extra), and a test of another tier than
# its module's says so with its own marker. ``fast`` is every test outside workflow, slurm and vla: `pytest -m
# fast` is the developer's tier, and `.ci/run` runs it first. Collection refuses a module without a tier and a
# test whose fixtures belong to a slower tier than it declares, so that no test lands in the wrong tier.
TIERS = ("unit", "sim", "workflow", "slurm", "vla")
SLOW = {"workflow", "slurm", "vla"}
# fixtures that decide a test's tier: the simulator's, and the tiny DAG's run
SIM_FIXTURES, WORKFLOW_FIXTURES = {"env_factory", "rollout"}, {"tiny_run"}


def _tiers(marks) -> set[str]:
    return {m.name for m in marks} & set(TIERS)


def pytest_collection_modifyitems(config, items):
    problems = []
    for item in items:
        module_tiers = _tiers(
            getattr(item.module, "pytestmark", [])
            if isinstance(getattr(item.module, "pytestmark", []), list)
            else [item.module.pytestmark]
        )
        if not module_tiers:
            problems.append(
                f"{item.module.__file__}: no tier marker (pytestmark = pytest.mark.<one of {TIERS}>)"
            )
            continue
        tiers = _tiers(item.iter_markers())
        fixtures = set(item.fixturenames)
        if fixtures & WORKFLOW_FIXTURES and not tiers & {"workflow", "slurm"}:
            problems.append(f"{item.nodeid}: reads the tiny DAG's run but is not marked workflow")
        if fixtures & SIM_FIXTURES and tiers == {"unit"}:
            problems.append(f"{item.nodeid}: steps the simulator but is marked unit alone (mark it sim)")
        if "tiny_run" in fixtures or "slurm" in tiers:  # the SLURM test asks for the tiny run at run time
            # one xdist worker runs every reader of the tiny run (`-n 2 --dist loadgroup`), so it is run once
            item.add_marker(pytest.mark.xdist_group("tiny_run"))
        if not tiers & SLOW:
            item.add_marker(pytest.mark.fast)
    if problems:
        raise pytest.UsageError("tests in the wrong tier:\n  " + "\n  ".join(problems))
    # The SLURM test first: it builds the tiny run while its own cluster run goes on (stable: the rest keep
    # their order)
    items.sort(key=lambda item: "slurm" not in _tiers(item.iter_markers()))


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
