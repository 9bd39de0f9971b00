"""Tiny randomly initialised Pi0.5 checkpoints built locally, for the VLA tests (no hub, seconds on a CPU).

LeRobot's Pi0.5 builds its PaliGemma and action expert from fixed variant tables (``get_gemma_config``) and a
SigLIP so400m vision config; :func:`tiny_pi05_arch` patches both to a few thousand-wide layers while every
other line of LeRobot's model, processors and loader runs unchanged. It must stay active while such a
checkpoint is loaded (the loader rebuilds the architecture from the variant names in config.json).
"""

from __future__ import annotations

import contextlib
from pathlib import Path
from unittest import mock

import numpy as np

WIDTH, DEPTH = 32, 3
INSTRUCTION_WORDS = ("task state action put the bowl on stove open middle top drawer of cabinet wine bottle and "
                     "inside push plate to front cream cheese in turn rack").split()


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

    with mock.patch.object(m, "get_gemma_config", lambda variant: tiny), \
            mock.patch.object(m, "PaliGemmaForConditionalGenerationWithPiGemma", paligemma):
        yield


def word_tokenizer(directory: Path) -> Path:
    """A word-level tokenizer over the LIBERO-Goal instruction words, the 256 state bins and punctuation."""
    from tokenizers import Tokenizer, models, normalizers, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    vocab = {"<pad>": 0, "<unk>": 1, "<bos>": 2, "<eos>": 3}
    for w in (*INSTRUCTION_WORDS, *map(str, range(256)), ",", ":", ";"):
        vocab.setdefault(w, len(vocab))
    tok = Tokenizer(models.WordLevel(vocab, unk_token="<unk>"))
    tok.normalizer = normalizers.Lowercase()
    tok.pre_tokenizer = pre_tokenizers.Sequence([pre_tokenizers.WhitespaceSplit(), pre_tokenizers.Punctuation()])
    PreTrainedTokenizerFast(tokenizer_object=tok, pad_token="<pad>", unk_token="<unk>", bos_token="<bos>",
                            eos_token="<eos>").save_pretrained(directory)
    return directory


def build_tiny_pi05(directory: Path, cameras: int = 2, chunk_size: int = 10, seed: int = 0) -> Path:
    """Save a tiny random Pi0.5 as LeRobot saves a checkpoint: config, weights, pre/post-processors with
    quantile statistics of LIBERO-like state and action ranges, and a local tokenizer. Call inside
    :func:`tiny_pi05_arch`."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.factory import make_pre_post_processors
    from lerobot.policies.pi05 import PI05Config, PI05Policy
    import lerobot.policies.pi05.processor_pi05 as processor

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tokenizer = word_tokenizer(directory / "tokenizer")
    images = {f"observation.images.image{'' if i == 0 else i + 1}": PolicyFeature(FeatureType.VISUAL, (3, 56, 56))
              for i in range(cameras)}
    cfg = PI05Config(device="cpu", image_resolution=(56, 56), chunk_size=chunk_size, n_action_steps=chunk_size,
                     num_inference_steps=2, tokenizer_max_length=40,
                     input_features={**images, "observation.state": PolicyFeature(FeatureType.STATE, (8,))},
                     output_features={"action": PolicyFeature(FeatureType.ACTION, (7,))})
    torch.manual_seed(seed)
    PI05Policy(cfg).save_pretrained(directory)

    def quantiles(lo, hi):
        lo, hi = np.asarray(lo, np.float32), np.asarray(hi, np.float32)
        return {"q01": lo, "q99": hi, "min": lo, "max": hi, "mean": (lo + hi) / 2, "std": (hi - lo) / 4}

    stats = {"observation.state": quantiles([-0.3, -0.3, 0.8, -3.2, -3.2, -3.2, -0.01, -0.05],
                                            [0.3, 0.3, 1.3, 3.2, 3.2, 3.2, 0.05, 0.01]),
             "action": quantiles([-1.0] * 6 + [-1.0], [1.0] * 6 + [1.0])}
    step = processor.TokenizerProcessorStep
    with mock.patch.object(processor, "TokenizerProcessorStep",
                           lambda **kw: step(**{**kw, "tokenizer_name": str(tokenizer)})):
        pre, post = make_pre_post_processors(cfg, dataset_stats=stats)
    pre.save_pretrained(directory)
    post.save_pretrained(directory)
    return directory
