"""The learned imitation policy: a conditional flow-matching model of H-step action chunks.

Inputs (``ObservationInputs``): frozen EfficientNet-Lite0 features of the agent view, the proprioception
and the instruction's MiniLM embedding, standardised with the training data's statistics. A trunk of
``depth`` GELU layers maps them to the policy's representation (``final``: the normed last layer, what the
action head reads: the analogue of Pi0.5's ``vlm_final``); a velocity head predicts the flow from noise to
the (standardised) chunk. Sampling integrates that flow with ``flow_matching``'s ODE solver from a noise
the caller gives, so every chunk is a function of its noise, as in Pi0.5.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__

CHECKPOINT_FORMAT = "vlaprobe.learned_policy/1"
ACTION_DIM = 7


class CheckpointError(ValueError):
    """A learned-policy checkpoint that is missing, of another format, or of other inputs than expected."""


@dataclass(frozen=True)
class LearnedPolicyConfig:
    """Architecture and training settings of one learned policy (all of them are in its checkpoint)."""

    chunk_size: int = 10
    image_layers: tuple[str, ...] = ("head",)  # EfficientNet-Lite0 layers of the agent view, concatenated
    width: int = 256
    depth: int = 3  # trunk layers: trunk.0 .. trunk.{depth-1}
    head_width: int = 256
    head_depth: int = 3
    time_dim: int = 32
    ode_steps: int = 10  # Euler steps of the sampling ODE
    epochs: int = 40
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_layers", tuple(self.image_layers))
        for name in (
            "chunk_size",
            "width",
            "depth",
            "head_width",
            "head_depth",
            "time_dim",
            "ode_steps",
            "epochs",
            "batch_size",
        ):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"learned policy: {name} must be >= 1, got {getattr(self, name)}")
        if not self.image_layers:
            raise ValueError("learned policy: image_layers must name at least one EfficientNet-Lite0 layer")

    @property
    def layer_names(self) -> tuple[str, ...]:
        """The representation a backbone of this policy can read, bottom to top."""
        return ("input", *(f"trunk.{i}" for i in range(self.depth)), "final")


@dataclass
class Standardizer:
    """Per-column mean and standard deviation of the training data (a constant column keeps sd 1)."""

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, x: np.ndarray) -> Standardizer:
        x = np.asarray(x, np.float64)
        sd = x.std(axis=0)
        return cls(x.mean(axis=0).astype(np.float32), np.where(sd > 1e-6, sd, 1.0).astype(np.float32))


@dataclass
class Dims:
    """The input widths a checkpoint was trained on: image features, proprioception, instruction embedding."""

    image: int
    proprio: int
    text: int

    @property
    def total(self) -> int:
        return self.image + self.proprio + self.text


def _module(cfg: LearnedPolicyConfig, dims: Dims):
    """The torch modules (built lazily: nothing imports torch before a model exists)."""
    import torch
    from torch import nn

    class FlowChunkNet(nn.Module):
        def __init__(self):
            super().__init__()
            self.trunk = nn.ModuleList(
                nn.Sequential(nn.Linear(dims.total if i == 0 else cfg.width, cfg.width), nn.GELU())
                for i in range(cfg.depth)
            )
            self.final_norm = nn.LayerNorm(cfg.width)
            flat = cfg.chunk_size * ACTION_DIM
            layers: list[nn.Module] = []
            d = flat + cfg.time_dim + cfg.width
            for _ in range(cfg.head_depth - 1):
                layers += [nn.Linear(d, cfg.head_width), nn.GELU()]
                d = cfg.head_width
            layers.append(nn.Linear(d, flat))
            self.head = nn.Sequential(*layers)
            freqs = torch.exp(-math.log(1000.0) * torch.arange(cfg.time_dim // 2) / max(1, cfg.time_dim // 2))
            self.register_buffer("freqs", freqs, persistent=False)

        def represent(self, x):
            """Every layer of the representation for standardised inputs ``x``: input, trunk.N, final."""
            out = {"input": x}
            h = x
            for i, block in enumerate(self.trunk):
                h = block(h)
                out[f"trunk.{i}"] = h
            out["final"] = self.final_norm(h)
            return out

        def time_embedding(self, t):
            arg = t.reshape(-1, 1) * self.freqs.reshape(1, -1) * 2 * math.pi
            emb = torch.cat([torch.sin(arg), torch.cos(arg)], dim=1)
            if emb.shape[1] < cfg.time_dim:
                emb = torch.cat([emb, t.reshape(-1, 1)], dim=1)
            return emb

        def velocity(self, x_t, t, final):
            """The flow at (flattened standardised chunk ``x_t``, time ``t`` in [0, 1]) given ``final``."""
            t = t.reshape(-1).expand(x_t.shape[0]) if t.numel() == 1 else t.reshape(-1)
            return self.head(torch.cat([x_t, self.time_embedding(t), final], dim=1))

    return FlowChunkNet()


@dataclass
class LearnedPolicyModel:
    """A trained (or freshly initialised) policy: config, input widths, statistics and the torch network."""

    cfg: LearnedPolicyConfig
    dims: Dims
    inputs: Standardizer
    actions: Standardizer  # over the flattened chunk (chunk_size * 7)
    net: Any = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.net is None:
            import torch

            torch.manual_seed(self.cfg.seed)
            self.net = _module(self.cfg, self.dims)
        self.net.eval()

    def _tensor(self, x: np.ndarray):
        import torch

        return torch.from_numpy(np.ascontiguousarray(x, dtype=np.float32))

    def standardized(self, inputs: np.ndarray):
        """(B, dims.total) raw inputs as the standardised tensor the trunk reads."""
        x = np.asarray(inputs, np.float32)
        if x.ndim != 2 or x.shape[1] != self.dims.total:
            raise ValueError(f"learned policy: inputs must be (B, {self.dims.total}), got {x.shape}")
        return self._tensor((x - self.inputs.mean) / self.inputs.std)

    def represent(self, inputs: np.ndarray, layers: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Float32 features of every (or the named) representation layer for B raw input rows."""
        import torch

        with torch.inference_mode():
            out = self.net.represent(self.standardized(inputs))
        names = self.cfg.layer_names if layers is None else layers
        return {n: out[n].numpy().astype(np.float32) for n in names}

    def sample(self, inputs: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """Chunks (K, H, 7) for one observation's raw inputs (1, D) and K noises (K, H, 7): the ODE from each
        noise at t=0 to the chunk at t=1 (Euler, ``ode_steps``), unstandardised."""
        import torch
        from flow_matching.solver import ODESolver

        noise = np.asarray(noise, np.float32)
        k, flat = noise.shape[0], self.cfg.chunk_size * ACTION_DIM
        if noise.shape[1:] != (self.cfg.chunk_size, ACTION_DIM):
            raise ValueError(
                f"learned policy: noise must be (K, {self.cfg.chunk_size}, {ACTION_DIM}), got {noise.shape}"
            )
        with torch.inference_mode():
            final = self.net.represent(self.standardized(inputs))["final"]
            final = final.expand(k, -1) if final.shape[0] == 1 else final
            solver = ODESolver(velocity_model=lambda x, t: self.net.velocity(x, t, final))
            x1 = solver.sample(
                x_init=self._tensor(noise.reshape(k, flat)),
                step_size=1.0 / self.cfg.ode_steps,
                method="euler",
                time_grid=torch.tensor([0.0, 1.0]),
            )
        chunks = x1.numpy() * self.actions.std + self.actions.mean
        return chunks.reshape(k, self.cfg.chunk_size, ACTION_DIM).astype(np.float32)

    # ------------------------------------------------------------------ files
    def save(self, path: str | Path) -> None:
        """One torch file: format, config, input widths, statistics, weights and the training metadata."""
        import torch

        torch.save(
            {
                "format": CHECKPOINT_FORMAT,
                "version": __version__,
                "config": dataclasses.asdict(self.cfg),
                "dims": dataclasses.asdict(self.dims),
                "inputs": {"mean": self.inputs.mean, "std": self.inputs.std},
                "actions": {"mean": self.actions.mean, "std": self.actions.std},
                "state_dict": self.net.state_dict(),
                "metadata": self.metadata,
            },
            str(path),
        )


def read_checkpoint(path: str | Path, who: str) -> dict[str, Any]:
    """The checkpoint's contents; a missing file or another format is refused naming the file."""
    import torch

    path = Path(path).expanduser()
    if not path.is_file():
        raise CheckpointError(
            f"{who}: no learned-policy checkpoint at {str(path)!r} (the train_policy rule writes "
            f"the DAG's: results/policies/learned/policy.pt)"
        )
    try:
        blob = torch.load(str(path), map_location="cpu", weights_only=False)
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the same refusal
        raise CheckpointError(
            f"{who}: {str(path)!r} is not a readable learned-policy checkpoint ({exc})"
        ) from exc
    if not isinstance(blob, dict) or blob.get("format") != CHECKPOINT_FORMAT:
        found = blob.get("format") if isinstance(blob, dict) else type(blob).__name__
        raise CheckpointError(
            f"{who}: {str(path)!r} is not a {CHECKPOINT_FORMAT} checkpoint (found {found!r})"
        )
    return blob


def load_model(path: str | Path, who: str, expect: Dims | None = None) -> LearnedPolicyModel:
    """Load a checkpoint; with ``expect``, refuse one trained on other input widths (naming both)."""
    blob = read_checkpoint(path, who)
    cfg = LearnedPolicyConfig(**blob["config"])
    dims = Dims(**blob["dims"])
    if expect is not None and dims != expect:
        raise CheckpointError(f"{who}: {str(path)!r} was trained on inputs {dims} but is fed {expect}")
    model = LearnedPolicyModel(
        cfg,
        dims,
        Standardizer(**blob["inputs"]),
        Standardizer(**blob["actions"]),
        metadata=blob.get("metadata", {}),
    )
    try:
        model.net.load_state_dict(blob["state_dict"], strict=True)
    except RuntimeError as exc:
        raise CheckpointError(f"{who}: {str(path)!r} does not match its own config: {exc}") from exc
    model.net.eval()
    return model
