"""Behaviour cloning of the learned policy by conditional flow matching (``flow_matching``'s affine
conditional-OT path: x_t = t x_1 + (1 - t) x_0 from noise x_0 to the demonstrated chunk x_1, the model
regresses the path's velocity x_1 - x_0). Seeded: the same data, settings and thread count give the same
weights bit for bit (the checkpoint's metadata also holds the training time)."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from .data import Demonstrations
from .model import ACTION_DIM, LearnedPolicyConfig, LearnedPolicyModel, Standardizer

log = logging.getLogger(__name__)


def train_policy(
    demos: Demonstrations, cfg: LearnedPolicyConfig, threads: int = 2, log_every: int = 1
) -> LearnedPolicyModel:
    """Fit a fresh model on ``demos``; the returned model's metadata holds the training curve (mean loss
    per epoch), the data it saw (files, episodes per task, frames) and the training time."""
    import torch
    from flow_matching.path import CondOTProbPath

    torch.set_num_threads(max(1, int(threads)))
    n, flat = len(demos.inputs), cfg.chunk_size * ACTION_DIM
    if demos.chunks.shape[1:] != (cfg.chunk_size, ACTION_DIM):
        raise ValueError(
            f"learned policy: demonstration chunks are {demos.chunks.shape[1:]}, the config wants "
            f"({cfg.chunk_size}, {ACTION_DIM})"
        )
    chunks = demos.chunks.reshape(n, flat)
    model = LearnedPolicyModel(cfg, demos.dims, Standardizer.fit(demos.inputs), Standardizer.fit(chunks))
    x = model.standardized(demos.inputs)
    y = torch.from_numpy(((chunks - model.actions.mean) / model.actions.std).astype(np.float32))
    net = model.net.train()
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    steps = cfg.epochs * int(np.ceil(n / cfg.batch_size))
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(1, steps))
    path = CondOTProbPath()
    gen = torch.Generator().manual_seed(cfg.seed)
    order_rng = np.random.default_rng(cfg.seed)
    curve: list[float] = []
    t0 = time.perf_counter()
    for epoch in range(cfg.epochs):
        perm = torch.from_numpy(order_rng.permutation(n))
        total = 0.0
        for start in range(0, n, cfg.batch_size):
            idx = perm[start : start + cfg.batch_size]
            x1 = y[idx]
            x0 = torch.randn(x1.shape, generator=gen)
            t = torch.rand(x1.shape[0], generator=gen)
            sample = path.sample(x_0=x0, x_1=x1, t=t)
            final = net.represent(x[idx])["final"]
            loss = torch.mean((net.velocity(sample.x_t, sample.t, final) - sample.dx_t) ** 2)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        curve.append(total / n)
        if (epoch + 1) % log_every == 0 or epoch + 1 == cfg.epochs:
            log.info(
                "epoch %d/%d: flow-matching loss %.4f (%.0f s)",
                epoch + 1,
                cfg.epochs,
                curve[-1],
                time.perf_counter() - t0,
            )
    net.eval()
    model.metadata = {
        "curve": curve,
        "train_s": time.perf_counter() - t0,
        "threads": int(threads),
        "data": {
            "files": demos.files,
            "episodes": len(demos.episodes),
            "frames": int(n),
            "tasks": demos.tasks,
            "episode_ids": demos.episodes,
        },
    }
    return model


def describe(model: LearnedPolicyModel) -> dict[str, Any]:
    """A JSON-ready summary of a trained model: settings, input widths, data and curve."""
    import dataclasses

    return {
        "config": dataclasses.asdict(model.cfg),
        "dims": dataclasses.asdict(model.dims),
        "parameters": int(sum(p.numel() for p in model.net.parameters())),
        **model.metadata,
    }


def run_training(
    demos: list[str],
    features: dict[str, list[str]],
    checkpoint: str,
    training: str,
    model: dict[str, Any],
    threads: int = 2,
) -> LearnedPolicyModel:
    """The train_policy job: demonstrations (rollout shards and their EfficientNet-Lite0 feature shards per
    layer) -> the checkpoint and a JSON of its settings, data, curve and time; both appear together."""
    import json
    import resource

    from ..storage.atomic import atomic_outputs
    from .data import ObservationEncoder, load_demonstrations

    cfg = LearnedPolicyConfig(**model)
    t0 = time.perf_counter()
    data = load_demonstrations(demos, features, cfg.chunk_size, ObservationEncoder(cfg.image_layers))
    log.info(
        "demonstrations: %d successful episodes, %d frames from %d shards (%.1f s); per task %s",
        len(data.episodes),
        len(data.inputs),
        len(demos),
        time.perf_counter() - t0,
        data.tasks,
    )
    trained = train_policy(data, cfg, threads=threads, log_every=max(1, cfg.epochs // 10))
    summary = describe(trained) | {
        "load_s": time.perf_counter() - t0 - trained.metadata["train_s"],
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }
    with atomic_outputs({"checkpoint": checkpoint, "training": training}) as tmp:
        trained.save(tmp["checkpoint"])
        tmp["training"].write_text(json.dumps(summary, indent=1))
    log.info(
        "wrote %s: final loss %.4f after %d epochs in %.0f s",
        checkpoint,
        trained.metadata["curve"][-1],
        cfg.epochs,
        trained.metadata["train_s"],
    )
    return trained
