"""Exact simulator snapshots: everything that decides the future of a LIBERO episode.

``sim.get_state()`` + ``set_state_from_flattened()`` is not exact (it drops warm-starts, activations,
controls and every derived quantity), and the physics is only part of the story: robosuite keeps an episode
clock, the OSC controller and the gripper keep Python-side state, and LIBERO keeps per-object flags (the
stove's burner) and toggles ``model.site_rgba`` from them. A :class:`Snapshot` holds a full ``MjData`` copy
(``mj_copyData``), the mutable model colours, and a deep copy of the plain-valued attributes of each
stateful Python object, so that restoring and replaying the same actions is bit-identical.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

import numpy as np

_PLAIN_SCALARS = (bool, int, float, complex, str, bytes, type(None), np.generic)


def is_plain(value: Any) -> bool:
    """True for values that are pure data: numbers, strings, arrays, and containers of those."""
    if isinstance(value, _PLAIN_SCALARS):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype != object
    if isinstance(value, (list, tuple)):
        return all(is_plain(v) for v in value)
    if isinstance(value, dict):
        return all(isinstance(k, (str, int)) and is_plain(v) for k, v in value.items())
    return False


def capture_attrs(obj: Any) -> dict[str, Any]:
    """A deep copy of every plain-valued attribute of ``obj`` (references to sims and models are skipped)."""
    return {k: copy.deepcopy(v) for k, v in vars(obj).items() if is_plain(v)}


def restore_attrs(obj: Any, state: dict[str, Any]) -> None:
    """Put captured attributes back; copies again, so one snapshot can be restored many times."""
    for k, v in state.items():
        setattr(obj, k, copy.deepcopy(v))


@dataclass(frozen=True, eq=False)
class Snapshot:
    """The complete state of one episode at one step; valid only for the episode it was taken in."""

    episode_token: int
    t: int
    data: Any  # mujoco.MjData: a full copy, derived quantities included
    site_rgba: np.ndarray
    geom_rgba: np.ndarray
    python_state: list[tuple[Any, dict[str, Any]]] = field(repr=False)
    wrapper_state: dict[str, Any] = field(repr=False, default_factory=dict)
