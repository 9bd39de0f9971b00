"""SmolVLA (LeRobot's ``SmolVLAPolicy``): SmolVLM with an action expert and a state token in the prefix."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .base import VLAAdapter


class SmolVLAAdapter(VLAAdapter):
    kind = "smolvla"
    module = "lerobot.policies.smolvla"
    policy_class = "SmolVLAPolicy"

    def configure(self, config: Any, *, num_inference_steps: int | None, vlm: str | None) -> None:
        """SmolVLA calls the flow steps ``num_steps``, builds its VLM from ``vlm_model_name`` (option ``vlm``: a
        local SmolVLM directory) and must not fetch VLM weights: they are in the checkpoint."""
        if num_inference_steps:
            config.num_steps = int(num_inference_steps)
        if vlm:
            config.vlm_model_name = str(Path(vlm).expanduser())
        config.load_vlm_weights = False

    def config_depth(self, config: dict, vlm: str | None) -> int | None:
        """SmolVLA keeps the first ``num_vlm_layers`` of its SmolVLM (all where <= 0); the SmolVLM's own
        depth is read where its directory is on this machine."""
        import json

        keep = int(config.get("num_vlm_layers", 16))
        vlm_conf = Path(vlm or config.get("vlm_model_name", "")).expanduser() / "config.json"
        full = None
        if vlm_conf.is_file():
            full = json.loads(vlm_conf.read_text()).get("text_config", {}).get("num_hidden_layers")
        if full is None:
            return keep if keep > 0 else None
        return min(keep, int(full)) if keep > 0 else int(full)

    def images(self, policy: Any, batch: dict) -> tuple[list, list]:
        return policy.prepare_images(batch)

    def vision_tower(self, model: Any) -> Any:
        return model.vlm_with_expert.get_vlm_model().vision_model

    def text_model(self, model: Any) -> Any:
        return model.vlm_with_expert.get_vlm_model().text_model

    def prefix_pass(self, policy: Any, batch: dict, images: list, img_masks: list) -> Any:
        import torch
        from lerobot.policies.smolvla import modeling_smolvla as m

        model = policy.model
        tokens, masks = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
        embs, pad, att = model.embed_prefix(
            images, img_masks, tokens, masks, state=policy.prepare_state(batch)
        )
        model.vlm_with_expert.forward(
            attention_mask=m.make_att_2d_masks(pad, att),
            position_ids=torch.cumsum(pad, dim=1) - 1,
            past_key_values=None,
            inputs_embeds=[embs, None],
            use_cache=True,
        )
        return pad
