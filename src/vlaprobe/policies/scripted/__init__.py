"""Scripted, privileged, stochastic experts for LIBERO tasks (the default policy without VLA weights)."""

from .expert import ScriptedExpert, ScriptedExpertConfig, expert_tasks, has_expert
from .planner import Phase
from .recipes import RECIPES

__all__ = ["RECIPES", "Phase", "ScriptedExpert", "ScriptedExpertConfig", "expert_tasks", "has_expert"]
