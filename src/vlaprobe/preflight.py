"""The preflight: greedy episodes of a task the paper's policy solves at ceiling, run with the configured
policy on its real device before any rollout or online job. A policy below the floor (a wrong checkpoint,
swapped cameras, the wrong prompt or image size) stops the DAG with what it saw and the known causes,
instead of hours of paper-scale episodes that measure a broken policy."""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .episodes import EpisodeJob
from .rollouts import run_episode

log = logging.getLogger(__name__)

KNOWN_CAUSES = (
    "a checkpoint not fine-tuned on LIBERO (LeRobot's lerobot/pi05_libero_base reaches 0% under lerobot-eval; "
    "lerobot/pi05_libero_finetuned 98% on LIBERO-Goal, huggingface/lerobot#2533)",
    "cameras fed to the wrong image features, or a camera missing (policy.cameras, sim.cameras)",
    "images at another size or rendering than the checkpoint was trained on (sim.height/width, sim.render_quality)",
    "a prompt format the checkpoint was not trained with",
    "observations read at another timing than the checkpoint was evaluated with (sim.observation_timing)",
    "weights that did not load (a random policy)",
)


class PreflightError(RuntimeError):
    """The configured policy failed its preflight: the DAG's policy jobs must not run."""


@dataclass(frozen=True, kw_only=True)
class PreflightJob(EpisodeJob):
    """The preflight's episodes: ``episodes`` greedy episodes of ``task`` from ``seed``, executing
    ``replan_every`` actions of each chunk; at least ``min_success`` of them must succeed."""

    episodes: int = 10
    min_success: float = 0.5
    seed: int = 0
    replan_every: int = 5

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.episodes < 1 or not 0 <= self.min_success <= 1:
            raise ValueError(
                f"need episodes >= 1 and 0 <= min_success <= 1, got {self.episodes}, {self.min_success}"
            )


def run_preflight(job: PreflightJob, out: str | Path) -> dict[str, Any]:
    """Run the preflight's episodes; write its result to ``out`` (JSON) if the policy passes, else raise
    :class:`PreflightError` naming the policy, the success seen, the floor and the known causes."""
    from .storage.atomic import atomic_outputs

    policy = job.make_policy()
    job.prepare_backend()
    env = job.make_env()
    outcomes, t0 = [], time.perf_counter()
    for i in range(job.episodes):
        ep = run_episode(
            env,
            policy,
            suite=job.suite,
            task=job.task,
            base_seed=job.seed,
            episode_index=i,
            replan_every=job.replan_every,
            mode="greedy",
            record=False,
        )
        outcomes.append(bool(ep.success))
        log.info(
            "preflight episode %d/%d: success=%s T=%d; successes so far %d/%d",
            i + 1,
            job.episodes,
            ep.success,
            ep.T,
            sum(outcomes),
            len(outcomes),
        )
    env.close()
    rate = sum(outcomes) / len(outcomes)
    model = job.policy_options.get("model")
    result = {
        "policy": job.policy,
        "model": model,
        "suite": job.suite,
        "task": job.task,
        "episodes": job.episodes,
        "successes": sum(outcomes),
        "success_rate": rate,
        "min_success": job.min_success,
        "outcomes": outcomes,
        "passed": rate >= job.min_success,
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    if not result["passed"]:
        who = f"{job.policy} ({model})" if model else job.policy
        causes = "; ".join(f"({i}) {c}" for i, c in enumerate(KNOWN_CAUSES, 1))
        raise PreflightError(
            f"preflight failed: {who} succeeded in {sum(outcomes)}/{job.episodes} greedy episodes of "
            f"{job.task} ({100 * rate:.0f}%), below the floor of {100 * job.min_success:.0f}% "
            f"(preflight.min_success). Known causes: {causes}"
        )
    with atomic_outputs({"out": out}) as tmp:
        Path(tmp["out"]).write_text(json.dumps(result, indent=1) + "\n")
    return result
