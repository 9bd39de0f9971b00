"""Scripted stochastic experts behind the Policy protocol, shaped like a sampled VLA.

Like Pi0.5, whose standard decode is one flow-matching draw with unit noise, the expert has one sampler:
``greedy_chunk`` is one draw of it from the episode's greedy stream (episode seed, step), exactly as
``VLAPolicy.greedy_chunk``, and ``sample_chunk`` a draw from the generator it is given. Random choice among
K samples is then greedy's equal in distribution, and selection can only help by finding the better
draws. The noise-free recipe (``noise_free_chunk``) is for calibration and tests: no online strategy
executes it (at temperature 0 every draw equals it).

Randomness sits where success is decided rather than in per-step jitter (which the closed loop absorbs);
``temperature`` scales all of it (``perception_temperature``, where set, the perception part alone):

* perception, re-done at every replan: every object or site the recipe looks at is perceived with an error
  of standard deviation ``perception_sigma * temperature``, of which a share ``perception_bias_share`` of
  the variance is a per-episode bias and the rest is re-drawn from (episode seed, step, object) at every
  observation. Greedy and the K candidates of one replan see the same observation, so the same error;
* the chunk's own draw: offsets of every perceived anchor not yet committed by a gripper event (grasp
  points, placement goals: each phase's ``perturb``, re-derived from the current perception at every
  replan), the duration of timed phases it enters (``timing``), a transient waypoint offset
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
    perception_temperature: float | None = None  # scale of the perception error; None: ``temperature``
    perception_bias_share: float = (
        0.5  # share of the perception variance fixed per episode; the rest per replan
    )

    def __post_init__(self) -> None:
        if self.chunk_size < 1:
            raise ValueError(f"chunk_size must be >= 1, got {self.chunk_size}")
        for k in (
            "temperature",
            "waypoint_sigma",
            "action_sigma",
            "perception_sigma",
            "perception_temperature",
        ):
            if (getattr(self, k) or 0) < 0:
                raise ValueError(f"{k} must be >= 0, got {getattr(self, k)}")
        if not 0.0 <= self.perception_bias_share <= 1.0:
            raise ValueError(f"perception_bias_share must be in [0, 1], got {self.perception_bias_share}")

    @property
    def perception_scale(self) -> float:
        """Standard deviation (m) of the perception error of one observation (bias and fresh part together)."""
        scale = self.temperature if self.perception_temperature is None else self.perception_temperature
        return self.perception_sigma * scale


def has_expert(task: str) -> bool:
    return task in RECIPES


def expert_tasks() -> list[str]:
    return list(RECIPES)


class ScriptedExpert:
    """A privileged waypoint expert for one LIBERO task (reads poses through ``EpisodeContext.env``)."""

    name = "scripted_expert"
    reads_images = False  # privileged: it reads object poses from the scene, not the camera

    def __init__(
        self, task: str, config: ScriptedExpertConfig = ScriptedExpertConfig(), gains: Gains = Gains()
    ):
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
        self._seen_t: int | None = None
        self._R0: np.ndarray | None = None
        self._runner = RecipeRunner(RECIPES[self.task](), self._gains)

    def _error(self, name: str) -> np.ndarray:
        """This observation's perception error of ``name``: the episode's bias plus a fresh draw for the step."""
        if name not in self._errors:
            cfg, key = self.config, seeds.name_key(name)
            share = cfg.perception_bias_share
            bias = seeds.generator(self._seed, seeds.STREAM_PERCEPTION, key).normal(0.0, 1.0, 3)
            fresh = seeds.generator(
                self._seed, seeds.STREAM_REPERCEPTION, int(self._seen_t or 0), key
            ).normal(0.0, 1.0, 3)
            self._errors[name] = cfg.perception_scale * (np.sqrt(share) * bias + np.sqrt(1.0 - share) * fresh)
        return self._errors[name]

    def _ctx(self, obs: dict[str, Any]) -> Ctx:
        if self._runner is None:
            raise RuntimeError("reset() the expert before asking for chunks")
        R = Rotation.from_quat(obs["eef_quat"]).as_matrix()  # xyzw, as the env reports it
        if int(obs["t"]) != self._seen_t:  # a new observation: perceive again
            self._seen_t, self._errors = int(obs["t"]), {}
        if self._R0 is None:
            self._R0 = R.copy()
        ctx = Ctx(
            Perceived(self._scene, self._error),
            np.asarray(obs["eef_pos"], float),
            R,
            int(obs["t"]),
            self._R0,
            self._runner.state.anchor,
            np.asarray(obs["eef_vel"], float) * CONTROL_DT,
        )
        self._runner.sync(ctx, obs["action_history"])
        ctx.anchor = self._runner.state.anchor
        return ctx

    def save_state(self) -> Any:
        """The expert's episode state (recipe progress, pending chunk plans, perception errors): with an
        env snapshot, what a branch needs to continue from the same point (``load_state``)."""
        if self._runner is None:
            raise RuntimeError("reset() the expert before saving its state")
        return self._runner.save(), self._copy_seen(self._errors, self._seen_t, self._R0)

    def load_state(self, state: Any) -> None:
        runner, seen = state
        self._runner.load(runner)
        self._errors, self._seen_t, self._R0 = self._copy_seen(*seen)

    @staticmethod
    def _copy_seen(errors: dict[str, np.ndarray], seen_t: int | None, R0: np.ndarray | None) -> tuple:
        """The perception state copied (its arrays; what ``copy.deepcopy`` gives, without its cost)."""
        return {k: v.copy() for k, v in errors.items()}, seen_t, None if R0 is None else R0.copy()

    @property
    def phase(self) -> str:
        return self._runner.phase_name if self._runner is not None else "start"

    def greedy_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        """The standard decode: one draw of the sampler from the stream of (episode seed, greedy, step)."""
        return self._runner_plan(obs, seeds.generator(self._seed, seeds.STREAM_GREEDY_NOISE, int(obs["t"])))

    def noise_free_chunk(self, obs: dict[str, Any]) -> np.ndarray:
        """The recipe with no chunk noise (perception error still applies): calibration and tests only."""
        return self._runner_plan(obs, None)

    def sample_chunk(self, obs: dict[str, Any], rng: np.random.Generator) -> np.ndarray:
        return self._runner_plan(obs, rng)

    def _runner_plan(self, obs: dict[str, Any], rng: np.random.Generator | None) -> np.ndarray:
        ctx = self._ctx(obs)
        cfg = self.config
        history = obs["action_history"]
        if rng is None or cfg.temperature == 0:
            return self._runner.plan(ctx, history, cfg.chunk_size)
        offset = rng.normal(0.0, cfg.waypoint_sigma * cfg.temperature, 3)
        noise = rng.normal(0.0, cfg.action_sigma * cfg.temperature, (cfg.chunk_size, 6))
        return self._runner.plan(
            ctx, history, cfg.chunk_size, offset, noise, EntryNoise(rng, cfg.temperature)
        )
