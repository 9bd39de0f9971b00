"""The backbone interface: a named, configured feature extractor over rollout frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pyarrow as pa


@dataclass(frozen=True)
class BackboneSpec:
    """One configured backbone: its config ``name``, its ``kind`` (registry key) and kind options."""

    name: str
    kind: str
    options: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_config(cls, entry: dict[str, Any]) -> "BackboneSpec":
        rest = {k: v for k, v in entry.items() if k not in ("name", "kind")}
        return cls(name=entry["name"], kind=entry["kind"], options=rest)


@runtime_checkable
class Backbone(Protocol):
    """Maps a batch of rollout frames to one float32 feature matrix per layer.

    ``columns`` are the rollout columns it reads; ``layers`` name its outputs (one feature shard each);
    ``oracle`` marks privileged features that a deployed policy could not see.
    """

    spec: BackboneSpec
    layers: tuple[str, ...]
    columns: tuple[str, ...]
    oracle: bool

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]: ...
