"""Pi0.5 (LeRobot's ``PI05Policy``): PaliGemma with an action expert; the state is tokenized into the prompt."""

from __future__ import annotations

from typing import Any

from .base import VLAAdapter

# LeRobot's ``get_gemma_config`` variants (0.6.1): the PaliGemma variant names its VLM depth.
GEMMA_DEPTH = {"gemma_300m": 18, "gemma_2b": 18}


class Pi05Adapter(VLAAdapter):
    kind = "pi05"
    module = "lerobot.policies.pi05"
    policy_class = "PI05Policy"

    def config_depth(self, config: dict, vlm: str | None) -> int | None:
        return GEMMA_DEPTH.get(config.get("paligemma_variant", "gemma_2b"))

    def images(self, policy: Any, batch: dict) -> tuple[list, list]:
        return policy._preprocess_images(batch)

    def vision_tower(self, model: Any) -> Any:
        return model.paligemma_with_expert.paligemma.model.vision_tower

    def text_model(self, model: Any) -> Any:
        return model.paligemma_with_expert.paligemma.model.language_model

    def prefix_pass(self, policy: Any, batch: dict, images: list, img_masks: list) -> Any:
        import torch
        from lerobot.policies.pi05 import modeling_pi05 as m

        model = policy.model
        tokens, masks = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
        embs, pad, att = model.embed_prefix(images, img_masks, tokens, masks)
        self.text_model(model).config._attn_implementation = "eager"  # as LeRobot's prefix pass sets it
        model.paligemma_with_expert.forward(
            attention_mask=m.prepare_attention_masks_4d(m.make_att_2d_masks(pad, att)),
            position_ids=torch.cumsum(pad, dim=1) - 1,
            past_key_values=None,
            inputs_embeds=[embs, None],
            use_cache=True,
        )
        return pad
