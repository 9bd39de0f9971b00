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


# Options every backbone accepts: its job's frames per call, torch threads and device, and the memory (MB)
# and runtime (minutes) its jobs ask a scheduler for.
COMMON_OPTIONS = ("batch_size", "threads", "device", "mem_mb", "runtime")


def check_options(spec: BackboneSpec, allowed: tuple[str, ...] | set[str]) -> None:
    """Refuse options a backbone kind does not know, naming the ones it does."""
    known = set(allowed) | set(COMMON_OPTIONS)
    unknown = set(spec.options) - known
    if unknown:
        raise ValueError(f"backbone {spec.name!r} ({spec.kind}): unknown option(s) {sorted(unknown)}; "
                         f"allowed: {sorted(known)}")


@runtime_checkable
class Backbone(Protocol):
    """Maps a batch of rollout frames to one float32 feature matrix per layer.

    ``columns`` are the rollout columns it reads; ``layers`` name its outputs (one feature shard each);
    ``oracle`` marks privileged features that a deployed policy could not see. A backbone whose
    ``columns`` include ``instruction`` is language-conditioned (goal swaps can move it).
    """

    spec: BackboneSpec
    layers: tuple[str, ...]
    columns: tuple[str, ...]
    oracle: bool

    def extract(self, frames: pa.Table) -> dict[str, np.ndarray]: ...


class TorchEncoder:
    """Shared parts of backbones that run a torch model: threads, device, image batches."""

    columns: tuple[str, ...] = ("image",)
    oracle = False
    default_threads = 2

    def set_threads(self, n: int) -> None:
        """Bound torch's intra-op threads to the job's share of the machine (the rule's ``threads``)."""
        import torch

        torch.set_num_threads(max(1, int(n)))

    @property
    def device(self) -> str:
        return str(self.spec.options.get("device", "cpu"))

    def image_batch(self, frames: pa.Table, mean, std, size: int | None = None):
        """Policy-camera PNGs of ``frames`` as a normalised (B, 3, H, W) float32 tensor on the device,
        bilinearly resized to ``size`` x ``size`` when given."""
        import torch

        from ..rollouts import decode_png

        images = np.stack([decode_png(b) for b in frames.column("image").to_pylist()])
        x = torch.from_numpy(np.ascontiguousarray(images.transpose(0, 3, 1, 2))).to(self.device)
        x = x.float().div_(255.0)
        if size is not None and tuple(x.shape[-2:]) != (size, size):
            x = torch.nn.functional.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
        m = torch.as_tensor(np.asarray(mean, np.float32), device=x.device).view(1, 3, 1, 1)
        s = torch.as_tensor(np.asarray(std, np.float32), device=x.device).view(1, 3, 1, 1)
        return (x - m) / s
