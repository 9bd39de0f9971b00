"""Policies behind one protocol: the scripted experts (the CPU default), the learned imitation policy trained
in the DAG, and LeRobot VLAs (the `vla` extra)."""

from __future__ import annotations

import dataclasses
from typing import Any

from ..vla import VLA_KINDS, VLAConfig
from .base import EpisodeContext, Policy, chunk_prefix
from .learned import LearnedOptions, LearnedPolicy
from .scripted import ScriptedExpert, ScriptedExpertConfig, expert_tasks, has_expert
from .vla import VLAPolicy

POLICIES = ("scripted_expert", "learned", *VLA_KINDS)


def policy_option_names(name: str) -> set[str]:
    """The config options policy ``name`` takes (its config dataclass's fields)."""
    if name == "scripted_expert":
        return {f.name for f in dataclasses.fields(ScriptedExpertConfig)}
    if name == "learned":
        return {f.name for f in dataclasses.fields(LearnedOptions)}
    if name in VLA_KINDS:
        return {f.name for f in dataclasses.fields(VLAConfig)} - {"kind"}
    raise KeyError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")


def make_policy(name: str, task: str, **options: Any) -> Policy:
    """Build policy ``name`` for ``task`` from config options; unknown names list the known ones."""
    if name == "scripted_expert":
        return ScriptedExpert(task, ScriptedExpertConfig(**options))
    if name == "learned":
        return LearnedPolicy(task, LearnedOptions(**options))
    if name in VLA_KINDS:
        return VLAPolicy(task, VLAConfig(kind=name, **options))
    raise KeyError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")


__all__ = [
    "POLICIES",
    "EpisodeContext",
    "chunk_prefix",
    "LearnedOptions",
    "LearnedPolicy",
    "Policy",
    "ScriptedExpert",
    "ScriptedExpertConfig",
    "VLAConfig",
    "VLAPolicy",
    "expert_tasks",
    "has_expert",
    "make_policy",
    "policy_option_names",
]
