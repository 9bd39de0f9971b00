"""Strict local loading of a LeRobot VLA with its saved pre/post-processor pipelines.

Loading goes through LeRobot's own ``from_pretrained`` and its processors (LIBERO image keys, the tokenizer,
quantile normalisation), from a local directory or the local Hugging Face cache only. LeRobot's Pi0.5 loader
returns a randomly initialised model when its weights fail to load, printing a message only, and its
generic loader (SmolVLA) loads non-strictly: :func:`load_vla` loads strictly, detects both and refuses,
unless ``allow_random_weights`` is set (tests).
"""

from __future__ import annotations

import contextlib
import functools
import io
import logging
from pathlib import Path
from typing import Any

from .adapters import adapter
from .configuration import RandomWeightsError, VLAConfig, VLAUnavailableError
from .model import LoadedVLA

log = logging.getLogger(__name__)

# Lines LeRobot's Pi0.5 loader prints when it keeps (part of) a random initialisation.
_RANDOM_WEIGHT_MARKERS = (
    "Returning model without loading pretrained weights",
    "Could not load state dict",
    "Missing keys when loading state dict",
)


def require_lerobot():
    """Import LeRobot or say how to install it."""
    try:
        import lerobot
    except ImportError as exc:
        raise VLAUnavailableError(
            "Pi0.5/SmolVLA need LeRobot 0.6.1: install vlaprobe's `vla` extra into a Python >= 3.12 environment "
            "(`pip install -e '.[vla]'` into a Python >= 3.12 environment; docs: VLAs and the paper config)"
        ) from exc
    return lerobot


def _resolve(cfg: VLAConfig) -> str:
    """The checkpoint's local directory (``hub.local_checkpoint``): LeRobot's Pi0.5 ``from_pretrained`` ignores
    ``local_files_only`` for its weights, so everything downstream reads this directory instead."""
    from ..hub import local_checkpoint

    return local_checkpoint(
        cfg.model,
        cfg.kind,
        cfg.revision,
        " (its tokenizer too: option `tokenizer:`)",
        what="LeRobot checkpoint",
    )


def _check_loaded(policy, path: str, printed: str, cfg: VLAConfig, error: Exception | None = None) -> None:
    """Refuse a model that LeRobot left (partly) randomly initialised."""
    problems = [m for m in _RANDOM_WEIGHT_MARKERS if m in printed]
    if error is not None:
        problems.append(f"{type(error).__name__}: {str(error).splitlines()[0][:300]}")
    if not problems:
        from safetensors import safe_open
        from transformers.utils import cached_file

        weights = cached_file(path, "model.safetensors", local_files_only=True)
        state = policy.state_dict()
        with safe_open(weights, "pt") as f:  # spot-check: a tensor of the file is the model's
            keys = [k for k in f.keys() if k in state or f"model.{k}" in state]
            if not keys:
                problems.append("no tensor name of the checkpoint is the model's")
            else:
                key = keys[len(keys) // 2]
                name = key if key in state else f"model.{key}"
                if not bool((f.get_tensor(key).to(state[name].dtype) == state[name].cpu()).all()):
                    problems.append(f"tensor {key} differs from the checkpoint")
    if problems and not cfg.allow_random_weights:
        raise RandomWeightsError(
            f"{cfg.kind}: the weights of {cfg.model!r} did not load ({'; '.join(problems)}); "
            f"refusing a randomly initialised model. LeRobot said:\n{printed.strip()}"
        )
    if problems:
        log.warning("%s: running with random weights (allow_random_weights): %s", cfg.kind, problems)


@functools.lru_cache(maxsize=2)
def load_vla(cfg: VLAConfig) -> LoadedVLA:
    """Load (once per process and config) a LeRobot VLA with its pre/post-processors."""
    require_lerobot()
    import torch
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.factory import make_pre_post_processors

    path = _resolve(cfg)
    kind = adapter(cfg.kind)
    cls = kind.policy_type()
    config = PreTrainedConfig.from_pretrained(path, local_files_only=True)
    config.device = cfg.device
    kind.configure(config, num_inference_steps=cfg.num_inference_steps, vlm=cfg.vlm)
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed):
            policy = cls.from_pretrained(path, config=config, local_files_only=True, strict=True)
    except torch.cuda.OutOfMemoryError:
        raise
    except (OSError, RuntimeError, ValueError, KeyError) as exc:  # strict loading: a missing weights file,
        # missing or mismatched tensors
        _check_loaded(None, path, printed.getvalue(), cfg, exc)  # raises unless random weights are allowed
        with contextlib.redirect_stdout(io.StringIO()):
            policy = cls(config).to(cfg.device)
    else:
        _check_loaded(policy, path, printed.getvalue(), cfg)
    overrides: dict[str, Any] = {"device_processor": {"device": cfg.device}}
    tokenizer = cfg.tokenizer or cfg.vlm
    if tokenizer:
        overrides["tokenizer_processor"] = {"tokenizer_name": str(Path(tokenizer).expanduser())}
    pre, post = make_pre_post_processors(
        policy.config, pretrained_path=path, preprocessor_overrides=overrides
    )
    return LoadedVLA(cfg, policy.eval(), pre, post)
