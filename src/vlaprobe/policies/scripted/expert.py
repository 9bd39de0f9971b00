"""Scripted stochastic experts behind the Policy protocol.

Randomness lives where success is decided rather than in per-step jitter (which the closed loop absorbs).
One temperature scales all of it:

* a per-episode perception error: every object or site the recipe looks at is perceived with a fixed
  Gaussian offset (``perception_sigma * temperature``), drawn from the episode seed; the greedy chunk is the
  noise-free recipe under that error;
* per-chunk perturbations drawn by ``sample_chunk`` from the generator it is given: the anchors of every
  phase the chunk enters (grasp offsets, approach heights: each phase's ``perturb``) and the duration of
  timed phases (``timing``), which persist once the chunk is executed; plus a transient waypoint offset
  (``waypoint_sigma``) and per-step action noise (``action_sigma``), scaled per phase by ``jitter``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ... import seeds
from ..base import EpisodeContext
from .planner import Ctx, EntryNoise, Gains, Perceived, RecipeRunner
from .recipes import RECIPES

CONTROL_DT = 0.05  # s per env step (20 Hz)


@dataclass(frozen=True)
class ScriptedExpertConfig:
    """Knobs of the scripted expert; lengths in metres."""

    chunk_size: int = 10
    temperature: float = 1.0
    waypoint_sigma: float = 0.01
    action_sigma: float = 0.05
    perception_sigma: float = 0.002

    def __post_init__(self) -> None:
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {self.chunk_size}")
        for k in ("temperature", "waypoint_sigma", "action_sigma", "perception_sigma"):
            if getattr(self, k) < 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)}")


def has_expert(task: str) -> bool:
    return task in RECIPES


def expert_tasks() -> list[str]:
    return list(RECIPES)


class ScriptedExpert:
    """A privileged waypoint expert for one LIBERO task (reads poses through ``EpisodeContext.env``)."""

    name = "scripted_expert"

    def __init__(self, task: str, config: ScriptedExpertConfig = ScriptedExpertConfig(), gains: Gains = Gains()):
        if task not in RECIPES:
            raise KeyError(f"no scripted expert for task {task!r}; experts exist for: {', '.join(RECIPES)}")
        self.task = task
        self.config = config
        self.chunk_size = config.chunk_size
        self._gains = gains
        self._runner: RecipeRunner | None = None

    def reset(self, episode: EpisodeContext) -> None:
        if episode.task != self.task:
            raise ValueError(f"expert for {self.task!r} cannot run task {episode.task!r}")
        if episode.env is None:
            raise ValueError("the scripted expert is privileged: EpisodeContext.env must be the LiberoEnv")
        self._scene = episode.env.scene
        self._seed = episode.episode_seed
        self._errors: dict[str, np.ndarray] = {}
        self._R0: np.ndarray | None = None
        self._runner = RecipeRunner(RECIPES[self.task](), self._gains)

    def _error(self, name: str) -> np.ndarray:
        if name not in self._errors:
            rng = seeds.generator(self._seed, seeds.STREAM_PERCEPTION, seeds.name_key(name))
            sigma = self.config.perception_sigma * self.config.temperature
            self._errors[name] = rng.normal(0.0, sigma, 3)
        return self._errors[name]

    def _ctx(self, obs: dict[str, Any]) -> Ctx:
        if self._runner is None:
            raise RuntimeError("reset() the expert before asking for chunks")
        R = Rotation.from_quat(obs["eef_quat"]).as_matrix()  # xyzw, as the env reports it
        if self._R0 is None:
            self._R0 = R.copy()
        ctx = Ctx(Perceived(self._scene, self._error), np.asarray(obs["eef_pos"], float), R, int(obs["t"]),
                  self._R0, self._runner.state.anchor, np.asarray(obs["eef_vel"], float) * CONTROL_DT)
        self._runner.sync(ctx, obs.get("last_action"))
        ctx.anchor = self._runner.state.anchor
        return ctx

    @property
    def phase(self) -> str:
        return self._runner.phase_name if self._runner is not None else "start"

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        return self._runner_plan(obs, None)

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return self._runner_plan(obs, rng)

    def _runner_plan(self, obs: dict[str, Any], rng: np.random.Generator | None) -> np.ndarray:
        ctx = self._ctx(obs)
        cfg = self.config
        if rng is None or cfg.temperature == 0:
            return self._runner.plan(ctx, cfg.chunk_size)
        offset = rng.normal(0.0, cfg.waypoint_sigma * cfg.temperature, 3)
        noise = rng.normal(0.0, cfg.action_sigma * cfg.temperature, (cfg.chunk_size, 6))
        return self._runner.plan(ctx, cfg.chunk_size, offset, noise, EntryNoise(rng, cfg.temperature))
