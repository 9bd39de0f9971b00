"""The episode runtime shared by rollout shards, online jobs and the regime measurements: a job's task,
policy and simulator settings with their fingerprint, starting episode ``i`` from its seed, and the
journals that let a job resume where it died, losing at most the episode it was running."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import pyarrow as pa

from . import __version__, seeds
from .policies import EpisodeContext, Policy, make_policy
from .storage.identity import config_sha
from .storage.journal import EpisodeJournal

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class EpisodeJob:
    """What every episode job has: the task, the policy and the simulator settings. Subclasses add their own
    fields; everything but ``volatile`` fields is a rerun trigger (the fingerprint)."""

    suite: str
    task: str
    policy: str = "scripted_expert"
    policy_options: dict[str, Any] = field(default_factory=dict)
    cameras: tuple[str, ...] = ("agentview",)
    height: int = 128
    width: int = 128
    max_steps: int = 300
    settle_steps: int = 10
    render_backend: str = "egl"
    render_quality: str = "libero"
    observation_timing: str = "fresh"

    volatile: ClassVar[tuple[str, ...]] = ()  # fields that change no episode (e.g. threads)

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))

    def settings(self) -> dict[str, Any]:
        """Every non-volatile field: the effective config section this job's results depend on."""
        return {k: v for k, v in dataclasses.asdict(self).items() if k not in self.volatile}

    def config_sha(self) -> str:
        """The hash of ``settings`` recorded in every artifact the job writes (``identity.config_sha``)."""
        return config_sha(self.settings())

    def fingerprint(self) -> str:
        """A hash of the package version, every non-volatile field and the bytes of a policy checkpoint file
        (a retrained learned policy at the same path is another policy): journals of other settings are not
        resumed."""
        d = self.settings()
        ckpt = Path(str(self.policy_options.get("checkpoint", ""))).expanduser()
        if ckpt.is_file():
            d["checkpoint_sha256"] = hashlib.sha256(ckpt.read_bytes()).hexdigest()
        blob = json.dumps(d, sort_keys=True, default=list)
        return hashlib.sha256(f"{__version__}|{blob}".encode()).hexdigest()[:16]

    def make_policy(self) -> Policy:
        return make_policy(self.policy, self.task, **self.policy_options)

    def prepare_backend(self) -> None:
        """Select the render backend and check it works here (before any journal or env exists)."""
        from .sim import check_backend, select_backend

        select_backend(self.render_backend)
        check_backend(self.render_backend)

    def make_env(self, cameras: Sequence[str] | None = None):
        """The LIBERO env of this job (call ``prepare_backend`` first); ``cameras``: other than the job's
        (none: physics only, no render context)."""
        from .sim import make_env

        return make_env(
            self.suite,
            self.task,
            self.cameras if cameras is None else cameras,
            self.height,
            self.width,
            self.max_steps,
            self.settle_steps,
            self.render_quality,
            self.observation_timing,
        )


def start_episode(
    env, policy: Policy, suite: str, task: str, base_seed: int, episode_index: int
) -> tuple[dict[str, Any], int, int]:
    """Reset ``env`` to episode ``episode_index`` of (``base_seed``, suite/task): official initial state
    ``episode_index % n_init_states``, env seed from the episode seed; the policy starts the same episode.
    Returns (first observation, episode seed, initial-state index)."""
    ep_seed = seeds.episode_seed(base_seed, suite, task, episode_index)
    init_index = episode_index % env.n_init_states
    obs = env.reset(init_index, seeds.env_seed(ep_seed))
    policy.reset(EpisodeContext(suite, task, env.instruction, init_index, ep_seed, env))
    return obs, ep_seed, init_index


class JobJournals:
    """One journal per output of a job (the same fingerprint): an episode is done once all of its tables
    are journaled; ``finalize`` writes every output in episode order."""

    def __init__(self, job: EpisodeJob, outputs: dict[str, str]):
        fp = job.fingerprint()
        self.journals: dict[str, EpisodeJournal] = {}
        try:
            for k, path in outputs.items():
                self.journals[k] = EpisodeJournal(path, fp)
        except BaseException:
            self.close()
            raise

    def __enter__(self) -> JobJournals:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Release every journal's lock (their episodes stay for a resume)."""
        for journal in self.journals.values():
            journal.close()

    def todo(self, indices: Iterable[int]) -> list[int]:
        """The episodes of ``indices`` still to run (logs how many a resumed job already has)."""
        indices = list(indices)
        done = set.intersection(*(j.done() for j in self.journals.values()))
        todo = [i for i in indices if i not in done]
        if len(todo) < len(indices):
            log.info("resuming: %d of %d episodes already journaled", len(indices) - len(todo), len(indices))
        return todo

    def write(self, index: int, tables: dict[str, pa.Table]) -> None:
        for k, journal in self.journals.items():
            journal.write(index, tables[k])

    def finalize(self, schemas: dict[str, pa.Schema]) -> dict[str, int]:
        """Rows written per output."""
        return {k: journal.finalize(schemas[k]) for k, journal in self.journals.items()}
