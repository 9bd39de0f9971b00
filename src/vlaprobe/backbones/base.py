"""The backbone interface: a named, configured feature extractor over rollout frames."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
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
    def from_config(cls, entry: dict[str, Any]) -> BackboneSpec:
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
        raise ValueError(
            f"backbone {spec.name!r} ({spec.kind}): unknown option(s) {sorted(unknown)}; "
            f"allowed: {sorted(known)}"
        )


def int_option(spec: BackboneSpec, key: str, default: int, low: int = 0, high: int = 2**63 - 1) -> int:
    """Option ``key`` as an integer within [low, high], ``default`` where absent; a float, a string or a bool
    is refused, not coerced (``dim: 2.5`` would silently be 2, ``seed: 1.7`` seed 1)."""
    value = spec.options.get(key, default)
    if not isinstance(value, int) or isinstance(value, bool) or not low <= value <= high:
        raise ValueError(
            f"backbone {spec.name!r} ({spec.kind}): option `{key}` must be an integer in "
            f"[{low}, {high}], got {value!r}"
        )
    return value


def required_option(spec: BackboneSpec, key: str, what: str) -> str:
    """The value of option ``key``, which the backbone kind cannot do without (``what``: what it names)."""
    if not spec.options.get(key):
        raise ValueError(f"backbone {spec.name!r} ({spec.kind}): option `{key}` ({what}) is required")
    return str(spec.options[key])


@dataclass(frozen=True)
class LayerNames:
    """The layer names a backbone kind accepts: fixed names and ``<prefix>.N``. Names are checked from the
    config alone (no weights needed); N against the model's depth once it is loaded."""

    fixed: tuple[str, ...]
    prefix: str

    def _parse(self, layer: str) -> tuple[bool, int | None]:
        layer = str(layer)
        if layer in self.fixed:
            return True, None
        head, _, n = layer.partition(".")
        return (head == self.prefix and n.isdigit()), (int(n) if n.isdigit() else None)

    def check(self, who: str, layers) -> tuple[str, ...]:
        """``layers`` as a tuple; refuses an empty list or a name of another form, listing the valid forms."""
        layers = tuple(layers)
        bad = [la for la in layers if not self._parse(la)[0]]
        if bad or not layers:
            forms = ", ".join(f"'{f}'" for f in self.fixed) + f" or '{self.prefix}.N'"
            raise ValueError(f"{who}: layers must be {forms}; got {bad or 'none'}")
        return layers

    def index(self, layer: str) -> int | None:
        """N of a ``<prefix>.N`` layer; None for a fixed name."""
        return self._parse(layer)[1]

    def check_depth(self, who: str, layers, top: int, note: str = "") -> None:
        """Refuse ``<prefix>.N`` outside 0..top (the loaded model's range)."""
        for layer in layers:
            n = self.index(layer)
            if n is not None and not 0 <= n <= top:
                raise ValueError(f"{who}: {layer} out of range: {self.prefix}.0..{self.prefix}.{top}{note}")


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
    # One thread per job: on a 2-core machine two one-thread feature jobs side by side finish more shards than
    # one two-thread job (torch's intra-op scaling is well below 2x at these batch sizes). Torch's kernels
    # depend on the thread count, so features differ from 2-thread ones at float rounding.
    default_threads = 1

    def set_threads(self, n: int) -> None:
        """Bound torch's intra-op threads to the job's share of the machine (the rule's ``threads``), now or
        as torch loads (``limit_torch_threads``: a job that only fuses stored shards imports no torch)."""
        from ..runtime import limit_torch_threads

        limit_torch_threads(n)

    @property
    def device(self) -> str:
        return str(self.spec.options.get("device", "cpu"))

    def check_layers_offline(self) -> None:
        """Refuse layer indices beyond the checkpoint's depth before any job, where its ``config.json`` is on
        this machine (no weights load); kinds that can tell their depth from it override this."""

    def checkpoint_config(self, model: str, revision: str | None = None) -> dict | None:
        """The checkpoint's ``config.json`` where it is on this machine; None where it is not (loading then
        fails naming the model)."""
        import json

        from ..hub import ModelNotFoundError, local_checkpoint

        try:
            path = Path(local_checkpoint(str(model), f"backbone {self.spec.name!r}", revision))
        except ModelNotFoundError:
            return None
        return json.loads((path / "config.json").read_text())

    def image_batch(self, frames: pa.Table, mean, std, size: int | None = None):
        """Policy-camera PNGs of ``frames`` as a normalised (B, 3, H, W) float32 tensor on the device,
        bilinearly resized to ``size`` x ``size`` when given."""
        from ..encoders import image_tensor
        from ..storage.frames import decode_images

        return image_tensor(np.stack(decode_images(frames)), mean, std, self.device, size)
