"""What every LeRobot VLA adapter answers: where its model keeps the parts vlaprobe reads."""

from __future__ import annotations

import importlib
from typing import Any


class VLAAdapter:
    """One LeRobot model kind: its policy class, its image preprocessing, its vision tower, its VLM text
    stack (``layers``, ``norm``) and the prefix pass that fills the VLM's cache (features are hooked there)."""

    kind: str = ""
    module: str = ""  # the LeRobot module that defines the policy class
    policy_class: str = ""

    def policy_type(self) -> type:
        return getattr(importlib.import_module(self.module), self.policy_class)

    def configure(self, config: Any, *, num_inference_steps: int | None, vlm: str | None) -> None:
        """Apply vlaprobe's load options to the checkpoint's LeRobot config (in place)."""
        if vlm:
            raise ValueError(f"{self.kind}: option `vlm` is for SmolVLA only")
        if num_inference_steps:
            config.num_inference_steps = int(num_inference_steps)

    def config_depth(self, config: dict, vlm: str | None) -> int | None:
        """The VLM's number of layers from the checkpoint's ``config.json`` alone (no LeRobot import, no
        weights), for config-time layer checks; None where the config does not tell."""
        return None

    def images(self, policy: Any, batch: dict) -> tuple[list, list]:
        """The policy's preprocessed images and their masks, as its ``sample_actions`` makes them."""
        raise NotImplementedError

    def vision_tower(self, model: Any) -> Any:
        raise NotImplementedError

    def text_model(self, model: Any) -> Any:
        """The VLM's text decoder: ``layers`` (each with ``input_layernorm``) and the final ``norm``."""
        raise NotImplementedError

    def prefix_pass(self, policy: Any, batch: dict, images: list, img_masks: list) -> Any:
        """Run the VLM over the prefix exactly as the policy's ``sample_actions`` does; returns its pad mask."""
        raise NotImplementedError
