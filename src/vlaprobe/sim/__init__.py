"""The LIBERO simulator: envs by suite and task name, exact snapshots, rendering backends."""

from .libero_env import (
    ACTION_DIM,
    NOOP_ACTION,
    OBSERVATION_TIMINGS,
    EpisodeOverError,
    LiberoEnv,
    SceneView,
    make_env,
)
from .render import BACKENDS, RENDER_QUALITIES, RenderBackendError, check_backend, select_backend
from .snapshot import Snapshot
from .tasks import (
    MAX_STEPS,
    SCENE_CAMERAS,
    TaskSpec,
    UnknownTaskError,
    get_task,
    init_states,
    list_suites,
    list_tasks,
)

__all__ = [
    "ACTION_DIM",
    "BACKENDS",
    "MAX_STEPS",
    "NOOP_ACTION",
    "OBSERVATION_TIMINGS",
    "EpisodeOverError",
    "LiberoEnv",
    "RENDER_QUALITIES",
    "RenderBackendError",
    "SCENE_CAMERAS",
    "SceneView",
    "Snapshot",
    "TaskSpec",
    "UnknownTaskError",
    "check_backend",
    "get_task",
    "init_states",
    "list_suites",
    "list_tasks",
    "make_env",
    "select_backend",
]
