"""Tiny randomly initialised Pi0.5, SmolVLA and LLaVA-style checkpoints built locally in seconds on a CPU,
with no hub: what the VLA tests and the GPU device check (tools/vla_gpu_check.py) load through the real
LeRobot and transformers code paths.

LeRobot's Pi0.5 builds its PaliGemma and action expert from fixed variant tables (``get_gemma_config``) and a
SigLIP so400m vision config; :func:`tiny_pi05_arch` patches both to a few dozen-wide layers while every
other line of LeRobot's model, processors and loader runs unchanged. It must stay active while such a
checkpoint is loaded (the loader rebuilds the architecture from the variant names in config.json).
SmolVLA builds its VLM from a SmolVLM directory (``vlm_model_name``): :func:`build_tiny_smolvla` writes a
tiny SmolVLM config, weights and processor beside the policy, so nothing needs patching.
"""

from __future__ import annotations

import contextlib
import sys
from pathlib import Path
from unittest import mock

import numpy as np

WIDTH, DEPTH = 32, 3  # both tiny VLMs: hidden width and number of layers
INSTRUCTION_WORDS = (
    "task state action put the bowl on stove open middle top drawer of cabinet wine bottle and "
    "inside push plate to front cream cheese in turn rack"
).split()


@contextlib.contextmanager
def tiny_pi05_arch():
    import lerobot.policies.pi05.modeling_pi05 as m

    tiny = m.GemmaConfig(width=WIDTH, depth=DEPTH, mlp_dim=64, num_heads=2, num_kv_heads=1, head_dim=16)
    real = m.PaliGemmaForConditionalGenerationWithPiGemma

    def paligemma(config):
        v = config.vision_config
        v.hidden_size, v.intermediate_size, v.num_hidden_layers, v.num_attention_heads = 48, 64, 2, 2
        v.projection_dim = config.text_config.hidden_size
        return real(config)

    with (
        mock.patch.object(m, "get_gemma_config", lambda variant: tiny),
        mock.patch.object(m, "PaliGemmaForConditionalGenerationWithPiGemma", paligemma),
    ):
        yield


# SmolVLM's processor and SmolVLA read these from the tokenizer (``tokenizer.fake_image_token_id``, ...).
SMOLVLM_SPECIAL = {
    "fake_image_token": "<fake_token_around_image>",
    "image_token": "<image>",
    "global_image_token": "<global-img>",
    "end_of_utterance_token": "<end_of_utterance>",
}


def word_tokenizer(extra: dict[str, str] | None = None):
    """A word-level tokenizer over the LIBERO-Goal instruction words, the 256 state bins and punctuation."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {"<pad>": 0, "<unk>": 1, "<bos>": 2, "<eos>": 3}
    for w in (*(extra or {}).values(), *INSTRUCTION_WORDS, *map(str, range(256)), ",", ":", ";"):
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.Sequence(
        [pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Punctuation()]
    )
    return PreTrainedTokenizerFast(
        tokenizer_object=tok,
        pad_token="<pad>",
        unk_token="<unk>",
        bos_token="<bos>",
        eos_token="<eos>",
        extra_special_tokens=extra or {},
    )


def quantile_stats() -> dict:
    """Normalisation statistics of LIBERO-like state and action ranges (every field LeRobot may ask for)."""

    def q(lo, hi):
        lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        return {"q01": lo, "q99": hi, "min": lo, "max": hi, "mean": (lo + hi) / 2, "std": (hi - lo) / 4}

    return {
        "observation.state": q(
            [-0.3, -0.3, 0.8, -3.2, -3.2, -3.2, -0.01, -0.05], [0.3, 0.3, 1.3, 3.2, 3.2, 3.2, 0.05, 0.01]
        ),
        "action": q([-1.0] * 7, [1.0] * 7),
    }


def _features(cameras: int, size: int, wrist_first: bool = False) -> dict:
    from lerobot.configs.types import FeatureType, PolicyFeature

    names = [f"observation.images.image{'' if i == 0 else i + 1}" for i in range(cameras)]
    images = {
        name: PolicyFeature(FeatureType.VISUAL, (3, size, size))
        for name in (names[::-1] if wrist_first else names)
    }
    return {
        "input_features": {**images, "observation.state": PolicyFeature(FeatureType.STATE, (8,))},
        "output_features": {"action": PolicyFeature(FeatureType.ACTION, (7,))},
    }


def build_tiny_pi05(
    directory: Path, cameras: int = 2, chunk_size: int = 10, seed: int = 0, wrist_first: bool = False
) -> Path:
    """Save a tiny random Pi0.5 as LeRobot saves a checkpoint: config, weights, pre/post-processors with
    quantile statistics of LIBERO-like state and action ranges, and a local tokenizer. Call inside
    :func:`tiny_pi05_arch`."""
    import lerobot.policies.pi05.processor_pi05 as processor
    import torch
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.pi05 import PI05Config, PI05Policy

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tokenizer = directory / "tokenizer"
    word_tokenizer().save_pretrained(tokenizer)
    cfg = PI05Config(
        device="cpu",
        image_resolution=(56, 56),
        chunk_size=chunk_size,
        n_action_steps=chunk_size,
        num_inference_steps=2,
        tokenizer_max_length=40,
        **_features(cameras, 56, wrist_first),
    )
    torch.manual_seed(seed)
    PI05Policy(cfg).save_pretrained(directory)
    step = processor.TokenizerProcessorStep  # the stock one names the hub's PaliGemma tokenizer
    with mock.patch.object(
        processor, "TokenizerProcessorStep", lambda **kw: step(**{**kw, "tokenizer_name": str(tokenizer)})
    ):
        pre, post = make_pre_post_processors(cfg, dataset_stats=quantile_stats())
    pre.save_pretrained(directory)
    post.save_pretrained(directory)
    return directory


def build_tiny_smolvla(directory: Path, cameras: int = 2, chunk_size: int = 10, seed: int = 0) -> Path:
    """Save a tiny random SmolVLA checkpoint and, in ``directory/vlm``, the tiny SmolVLM it is built on
    (config, weights, processor with SmolVLM's special tokens)."""
    import torch
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.smolvla import SmolVLAConfig, SmolVLAPolicy
    from transformers import (
        SmolVLMConfig,
        SmolVLMForConditionalGeneration,
        SmolVLMImageProcessor,
        SmolVLMProcessor,
        SmolVLMVideoProcessor,
    )

    directory = Path(directory)
    vlm = directory / "vlm"
    vlm.mkdir(parents=True, exist_ok=True)
    tok = word_tokenizer(SMOLVLM_SPECIAL)
    text = {
        "model_type": "llama",
        "hidden_size": WIDTH,
        "intermediate_size": 64,
        "num_hidden_layers": DEPTH,
        "num_attention_heads": 4,
        "num_key_value_heads": 2,
        "head_dim": 8,
        "vocab_size": len(tok),
        "max_position_embeddings": 512,
    }
    vision = {
        "hidden_size": 48,
        "intermediate_size": 64,
        "num_hidden_layers": 2,
        "num_attention_heads": 2,
        "image_size": 64,
        "patch_size": 8,
    }
    torch.manual_seed(seed)
    SmolVLMForConditionalGeneration(
        SmolVLMConfig(
            text_config=text, vision_config=vision, scale_factor=2, image_token_id=tok.image_token_id
        )
    ).save_pretrained(vlm)
    size = {"longest_edge": 64}
    SmolVLMProcessor(
        image_processor=SmolVLMImageProcessor(size=size, max_image_size=size, do_image_splitting=False),
        video_processor=SmolVLMVideoProcessor(size=size, max_image_size=size),
        tokenizer=tok,
        image_seq_len=4,
    ).save_pretrained(vlm)
    cfg = SmolVLAConfig(
        device="cpu",
        vlm_model_name=str(vlm),
        load_vlm_weights=False,
        num_vlm_layers=DEPTH,
        resize_imgs_with_padding=(64, 64),
        chunk_size=chunk_size,
        n_action_steps=chunk_size,
        num_steps=2,
        **_features(cameras, 64),
    )
    SmolVLAPolicy(cfg).save_pretrained(directory)
    pre, post = make_pre_post_processors(cfg, dataset_stats=quantile_stats())
    pre.save_pretrained(directory)
    post.save_pretrained(directory)
    return directory


def build_tiny_llava(directory: Path, own_code: bool = False, seed: int = 0) -> Path:
    """Save a tiny random LLaVA (CLIP vision tower, Llama LLM) with its processor: the layout of a transformers
    VLM checkpoint. ``own_code`` adds what OpenVLA's checkpoints have instead of a native class: a modelling
    file in the directory named by ``config.json``'s ``auto_map``."""
    import json

    import torch
    from transformers import CLIPImageProcessor, LlavaConfig, LlavaForConditionalGeneration, LlavaProcessor

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tok = word_tokenizer({"image_token": "<image>"})
    cfg = LlavaConfig(
        vision_config={
            "model_type": "clip_vision_model",
            "hidden_size": 48,
            "intermediate_size": 64,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "image_size": 32,
            "patch_size": 8,
        },
        text_config={
            "model_type": "llama",
            "hidden_size": WIDTH,
            "intermediate_size": 64,
            "num_hidden_layers": DEPTH,
            "num_attention_heads": 4,
            "num_key_value_heads": 2,
            "vocab_size": 32000,  # Llama's: has 29871
            "max_position_embeddings": 512,
        },
        image_token_index=tok.image_token_id,
        vision_feature_layer=-1,
        vision_feature_select_strategy="default",
    )
    cls = LlavaForConditionalGeneration
    if own_code:  # the model class comes from a file in the checkpoint, and saves its own key layout
        import importlib.util

        (directory / "modeling_tiny_vla.py").write_text(
            "from transformers import LlavaForConditionalGeneration\n\n\n"
            "class TinyVLAForActionPrediction(LlavaForConditionalGeneration):\n"
            '    """A checkpoint\'s own model class, as OpenVLA ships modeling_prismatic.py."""\n'
        )
        spec = importlib.util.spec_from_file_location("modeling_tiny_vla", directory / "modeling_tiny_vla.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        cls = module.TinyVLAForActionPrediction
        sys.modules[spec.name] = module  # transformers looks a model's module up while building it
    torch.manual_seed(seed)
    try:
        cls(cfg).save_pretrained(directory)
    finally:  # the loader under test must find the class through auto_map, not this import
        sys.modules.pop("modeling_tiny_vla", None)
    LlavaProcessor(
        image_processor=CLIPImageProcessor(size={"shortest_edge": 32}, crop_size={"height": 32, "width": 32}),
        tokenizer=tok,
        patch_size=8,
        vision_feature_select_strategy="default",
        num_additional_image_tokens=1,
    ).save_pretrained(directory)
    if own_code:
        config = json.loads((directory / "config.json").read_text())
        config["auto_map"] = {"AutoModelForVision2Seq": "modeling_tiny_vla.TinyVLAForActionPrediction"}
        (directory / "config.json").write_text(json.dumps(config, indent=2))
    return directory
