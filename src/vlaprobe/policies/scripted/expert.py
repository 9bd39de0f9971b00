"""Scripted stochastic experts behind the Policy protocol.

Randomness lives where success is decided rather than in per-step jitter (which the closed loop absorbs).
One temperature scales all of it:

* a per-episode perception error: every object or site the recipe looks at is perceived with a fixed
  Gaussian offset (``perception_sigma * temperature``, or ``perception_sigma * perception_temperature``
  where that is set), drawn from the episode seed; the greedy chunk is the noise-free recipe under that
  error. A separate perception scale puts greedy into a non-ceiling regime without making every sampled
  chunk worse: the regime the paper's best-of-K selection works in;
* per-chunk perturbations drawn by ``sample_chunk`` from the generator it is given: the anchors of every
  phase the chunk enters (grasp offsets, approach heights: each phase's ``perturb``) and the duration of
  timed phases (``timing``), which persist once the chunk is executed; plus a transient waypoint offset
  (``waypoint_sigma``) and per-step action noise (``action_sigma``), scaled per phase by ``jitter``.
"""

from __future__ import annotations

import copy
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
    perception_temperature: float | None = None  # scale of the perception error; None: ``temperature``

    def __post_init__(self) -> None:
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {self.chunk_size}")
        for k in ("temperature", "waypoint_sigma", "action_sigma", "perception_sigma", "perception_temperature"):
            if (getattr(self, k) or 0) < 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)}")

    @property
    def perception_scale(self) -> float:
        """Standard deviation (m) of the per-episode perception error."""
        scale = self.temperature if self.perception_temperature is None else self.perception_temperature
        return self.perception_sigma * scale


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
            self._errors[name] = rng.normal(0.0, self.config.perception_scale, 3)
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

    def save_state(self) -> Any:
        """The expert's episode state (recipe progress, pending chunk plans, perception errors): with an
        env snapshot, what a branch needs to continue from the same point (``load_state``)."""
        if self._runner is None:
            raise RuntimeError("reset() the expert before saving its state")
        return self._runner.save(), copy.deepcopy((self._errors, self._R0))

    def load_state(self, state: Any) -> None:
        runner, (errors, R0) = state
        self._runner.load(runner)
        self._errors, self._R0 = copy.deepcopy(errors), copy.deepcopy(R0)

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
