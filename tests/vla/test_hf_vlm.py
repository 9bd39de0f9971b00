"""transformers VLM/VLA features (kinds hf_vlm and openvla) on tiny random LLaVA checkpoints built locally:
each layer against the LLM's own layer inputs, goal conditioning, pooling, a checkpoint's own modelling
code through ``auto_map`` (OpenVLA's layout), and the refusals."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pytest

from vlaprobe.backbones import ModelNotFoundError, make_backbone
from vlaprobe.storage.frames import encode_png
from vlaprobe.vla.tiny import DEPTH, WIDTH, build_tiny_llava

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run

LAYERS = ["vision", "llm.0", f"llm.{DEPTH - 1}", "llm_final"]


@pytest.fixture(scope="module")
def llava(tmp_path_factory):
    return build_tiny_llava(tmp_path_factory.mktemp("llava") / "tiny_llava")


def frames(instructions, seed=0):
    img = np.random.default_rng(seed).integers(0, 256, (64, 64, 3), dtype=np.uint8)
    return pa.table({"image": [encode_png(img)] * len(instructions), "instruction": list(instructions)})


def test_layers_are_the_llms_own_layer_inputs(llava):
    import torch

    bb = make_backbone({"name": "llava", "kind": "hf_vlm", "model": str(llava), "layers": LAYERS})
    batch = frames(["open the middle drawer of the cabinet", "turn on the stove"])
    feats = bb.extract(batch)
    assert feats["vision"].shape == (2, 48) and all(feats[la].shape == (2, WIDTH) for la in LAYERS[1:])
    assert np.allclose(feats["vision"][0], feats["vision"][1])  # the image alone
    assert not np.allclose(feats["llm_final"][0], feats["llm_final"][1])  # the goal moves the LLM features

    net, proc = bb.load(), bb._processor
    prompts = [bb.prompt.format(instruction=t) for t in batch.column("instruction").to_pylist()]
    from PIL import Image

    from vlaprobe.storage.frames import decode_png

    inputs = proc(
        text=prompts,
        images=[Image.fromarray(decode_png(b)) for b in batch.column("image").to_pylist()],
        return_tensors="pt",
        padding=True,
    )
    text = net.model.language_model
    seen = {}

    def keep(i):
        def hook(module, inp, out):  # returns None: the output stays the module's
            seen[i] = (inp[0] if i >= 0 else out).detach().clone()

        return hook

    hooks = [text.layers[i].input_layernorm.register_forward_hook(keep(i)) for i in range(DEPTH)]
    hooks.append(text.norm.register_forward_hook(keep(-1)))
    with torch.inference_mode():
        net(**inputs)
    for h in hooks:
        h.remove()
    w = inputs["attention_mask"].unsqueeze(-1).float()
    pool = lambda h: ((h.float() * w).sum(1) / w.sum(1)).numpy()  # noqa: E731
    np.testing.assert_allclose(feats["llm.0"], pool(seen[0]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats[f"llm.{DEPTH - 1}"], pool(seen[DEPTH - 1]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats["llm_final"], pool(seen[-1]), rtol=1e-5, atol=1e-5)

    # Batching pads the shorter prompt; pooled features of a row do not depend on its batch.
    alone = bb.extract(frames(["turn on the stove"]))
    np.testing.assert_allclose(alone["llm_final"][0], feats["llm_final"][1], rtol=1e-4, atol=1e-5)
    last = make_backbone(
        {"name": "llava", "kind": "hf_vlm", "model": str(llava), "layers": ["llm_final"], "pooling": "last"}
    ).extract(batch)["llm_final"]
    n_valid = inputs["attention_mask"].sum(1) - 1
    np.testing.assert_allclose(last, seen[-1][torch.arange(2), n_valid].numpy(), rtol=1e-5, atol=1e-5)


def test_openvla_kind_loads_the_checkpoints_own_code(tmp_path, llava):
    own = build_tiny_llava(tmp_path / "own_code", own_code=True)
    with pytest.raises(
        ValueError, match="trust_remote_code: true"
    ):  # the checkpoint's code runs only when asked
        make_backbone({"name": "vla", "kind": "openvla", "model": str(own)})
    bb = make_backbone(
        {
            "name": "vla",
            "kind": "openvla",
            "model": str(own),
            "layers": ["llm.1"],
            "prompt": "<image>\nIn: What action should the robot take to {instruction}?\nOut:",
            "trust_remote_code": True,
        }
    )
    assert type(bb.load()).__name__ == "TinyVLAForActionPrediction"
    assert bb._processor.tokenizer.padding_side == "right"
    # OpenVLA's prompt ends with the empty token its predict_action appends, right after each row's prompt.
    from vlaprobe.backbones.hf_vlm import OPENVLA_ACTION_START

    texts = ["put the bowl on the stove", "open the top drawer of the cabinet and put the bowl inside"]
    enc = bb._processor.tokenizer(
        [bb.prompt.format(instruction=t) for t in texts], return_tensors="pt", padding=True
    )
    n = enc["attention_mask"].sum(1).tolist()
    out = bb._with_action_start(dict(enc))
    for row, length in enumerate(n):
        assert (
            out["input_ids"][row, length] == OPENVLA_ACTION_START
            and out["attention_mask"][row].sum() == length + 1
        )
        assert out["input_ids"][row, :length].tolist() == enc["input_ids"][row, :length].tolist()
    feats = bb.extract(frames(texts))["llm.1"]
    assert feats.shape == (2, WIDTH) and np.isfinite(feats).all()
    ref = make_backbone({"name": "ref", "kind": "hf_vlm", "model": str(own), "layers": ["llm.1"]})
    assert not np.allclose(feats, ref.extract(frames(texts))["llm.1"])  # the appended token is attended
    with pytest.raises(ModelNotFoundError, match="no OpenVLA modelling code"):
        make_backbone(
            {"name": "vla", "kind": "openvla", "model": str(llava), "trust_remote_code": True}
        ).load()


def test_refusals(tmp_path, llava):
    with pytest.raises(ModelNotFoundError, match="never downloads"):
        make_backbone(
            {"name": "vla", "kind": "openvla", "model": str(tmp_path / "absent"), "trust_remote_code": True}
        ).load()
    with pytest.raises(ValueError, match="out of range"):
        make_backbone({"name": "x", "kind": "hf_vlm", "model": str(llava), "layers": [f"llm.{DEPTH}"]}).load()
    with pytest.raises(
        ValueError, match=f"llm.{DEPTH} out of range: llm.0..llm.{DEPTH - 1}"
    ):  # config.json alone
        make_backbone(
            {"name": "x", "kind": "hf_vlm", "model": str(llava), "layers": [f"llm.{DEPTH}"]}
        ).check_layers_offline()
    make_backbone(
        {"name": "x", "kind": "hf_vlm", "model": str(llava), "layers": [f"llm.{DEPTH - 1}"]}
    ).check_layers_offline()
    with pytest.raises(ValueError, match="instruction"):
        make_backbone({"name": "x", "kind": "hf_vlm", "model": str(llava), "prompt": "no goal"})
    with pytest.raises(ValueError, match="pooling"):
        make_backbone({"name": "x", "kind": "hf_vlm", "model": str(llava), "pooling": "max"})
