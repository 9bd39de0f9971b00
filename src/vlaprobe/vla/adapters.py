"""The registry of LeRobot model kinds: one adapter per kind (add a kind here and in its own file)."""

from __future__ import annotations

from .base import VLAAdapter
from .pi05 import Pi05Adapter
from .smolvla import SmolVLAAdapter

ADAPTERS: dict[str, VLAAdapter] = {a.kind: a for a in (Pi05Adapter(), SmolVLAAdapter())}
VLA_KINDS: tuple[str, ...] = tuple(ADAPTERS)


def adapter(kind: str) -> VLAAdapter:
    if kind not in ADAPTERS:
        raise ValueError(f"unknown VLA kind {kind!r}; known: {', '.join(ADAPTERS)}")
    return ADAPTERS[kind]
