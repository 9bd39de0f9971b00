"""Policies behind one protocol: scripted experts now, LeRobot Pi0.5/SmolVLA later."""

from __future__ import annotations

from typing import Any

from .base import EpisodeContext, Policy
from .scripted import ScriptedExpert, ScriptedExpertConfig, expert_tasks, has_expert

POLICIES = ("scripted_expert",)


def make_policy(name: str, task: str, **options: Any) -> Policy:
    """Build policy ``name`` for ``task`` from config options; unknown names list the known ones."""
    if name == "scripted_expert":
        return ScriptedExpert(task, ScriptedExpertConfig(**options))
    raise KeyError(f"unknown policy {name!r}; known policies: {', '.join(POLICIES)}")


__all__ = ["POLICIES", "EpisodeContext", "Policy", "ScriptedExpert", "ScriptedExpertConfig", "expert_tasks",
           "has_expert", "make_policy"]
