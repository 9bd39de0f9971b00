"""LIBERO suites and tasks by name: instructions, BDDL files and the benchmark's official initial states."""

from __future__ import annotations

import functools
import os
import sys
from dataclasses import dataclass

import numpy as np

# Episode caps of the LIBERO suites as openpi and LeRobot evaluate them (LIBERO-Goal: 300 steps).
MAX_STEPS = {
    "libero_spatial": 220,
    "libero_object": 280,
    "libero_goal": 300,
    "libero_10": 520,
    "libero_90": 400,
}


# Camera names of the LIBERO scenes (every scene of libero_goal/spatial/object/10 has the first seven;
# paperview only some libero_10 scenes), read from their MuJoCo models: a config is checked against these
# names without building a scene; a scene-specific absence still fails when the env is built.
SCENE_CAMERAS = (
    "agentview",
    "robot0_eye_in_hand",
    "robot0_robotview",
    "frontview",
    "birdview",
    "sideview",
    "galleryview",
    "paperview",
)


class UnknownTaskError(ValueError):
    """A suite or task name that LIBERO does not know; the message lists the valid names."""


@dataclass(frozen=True)
class TaskSpec:
    """One LIBERO task: where its BDDL file is and what its instruction says."""

    suite: str
    name: str
    index: int
    instruction: str
    bddl_file: str
    n_init_states: int

    @property
    def max_steps(self) -> int:
        return MAX_STEPS.get(self.suite, 300)


def _one_libero_root() -> None:
    """Snakemake's script preamble puts site-packages on sys.path several times; the namespace package that
    carries LIBERO's assets then resolves to several identical roots and LIBERO refuses to load. Duplicate
    entries are dropped (the first of each kept, so import order is unchanged) right before LIBERO is first
    imported here, where every LIBERO import of the package starts: importing vlaprobe.sim changes nothing."""
    if len(set(sys.path)) != len(sys.path):
        sys.path[:] = list(dict.fromkeys(sys.path))


@functools.cache
def _benchmarks() -> dict:
    _one_libero_root()
    from libero.libero import benchmark

    return benchmark.get_benchmark_dict()


def list_suites() -> list[str]:
    """Names of the LIBERO suites that the installed benchmark ships (upstream five first)."""
    names = list(_benchmarks())
    upstream = [s for s in MAX_STEPS if s in names]
    return upstream + sorted(n for n in names if n not in upstream)


@functools.cache
def _suite(suite: str):
    if suite not in _benchmarks():
        raise UnknownTaskError(f"unknown LIBERO suite {suite!r}; known suites: {', '.join(list_suites())}")
    return _benchmarks()[suite]()


def list_tasks(suite: str) -> list[str]:
    """Task names of a suite, in the benchmark's order."""
    s = _suite(suite)
    return [s.get_task(i).name for i in range(s.n_tasks)]


@functools.cache
def get_task(suite: str, task: str) -> TaskSpec:
    """The spec of ``task`` in ``suite``; raises :class:`UnknownTaskError` naming the valid tasks."""
    names = list_tasks(suite)  # LIBERO is importable from here on (_benchmarks)
    from libero.libero import get_libero_path

    if task not in names:
        raise UnknownTaskError(f"unknown task {task!r} in suite {suite!r}; valid tasks: {', '.join(names)}")
    s = _suite(suite)
    i = names.index(task)
    t = s.get_task(i)
    bddl = os.path.join(get_libero_path("bddl_files"), t.problem_folder, t.bddl_file)
    return TaskSpec(
        suite=suite,
        name=task,
        index=i,
        instruction=t.language,
        bddl_file=bddl,
        n_init_states=int(len(s.get_task_init_states(i))),
    )


@functools.cache
def init_states(suite: str, task: str) -> np.ndarray:
    """The official initial states of a task (one flattened MuJoCo state per row)."""
    spec = get_task(suite, task)
    states = _suite(suite).get_task_init_states(spec.index)
    return np.asarray(states, dtype=np.float64)
