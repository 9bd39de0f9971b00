"""Feature shards of the baseline backbones, on a real rollout shard: contract, values, determinism."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest

from vlaprobe.backbones import BACKBONE_KINDS, make_backbone
from vlaprobe.backbones.efficientnet import IMAGENET_MEAN, IMAGENET_STD
from vlaprobe.config import ConfigError, validate_config
from vlaprobe.features import run_feature_shard
from vlaprobe.sim import list_tasks
from vlaprobe.storage.contracts import ContractError, check_feature_shard
from vlaprobe.storage.frames import decode_png

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator


def features(path) -> np.ndarray:
    return np.stack(pq.read_table(path).column("feature").to_numpy(zero_copy_only=False)).astype(np.float32)


def extract(tmp_path, rollout, entry, batch_size=5):
    out = tmp_path / f"{entry['name']}.parquet"
    run_feature_shard(entry, str(rollout), {"features": str(out)}, batch_size=batch_size)
    check_feature_shard(out, rollout)
    return out


def test_baselines_equal_their_definitions(rollout, tmp_path):
    frames = pl.read_parquet(rollout)
    proprio = features(extract(tmp_path, rollout, {"name": "p", "kind": "proprio"}))
    assert np.array_equal(proprio, np.stack(frames["proprio"].to_numpy()).astype(np.float32))
    outs = {layer: str(tmp_path / f"o_{layer}.parquet") for layer in ("goal", "relative", "raw")}
    run_feature_shard({"name": "o", "kind": "object_state"}, str(rollout), outs, batch_size=5)
    meta = pq.read_schema(outs["relative"]).metadata
    assert meta[b"vlaprobe.oracle"] == b"true"
    raw = np.stack(frames["object_state"].to_numpy()).astype(np.float32)
    assert np.array_equal(features(outs["raw"]), raw)
    # the relative layer, recomputed from the documented layout: bowl (object 0) relative to the gripper,
    # cream cheese minus bowl, the fingers, and the drawer/knob joints rounded to 0.01
    names = json.loads(pq.read_schema(rollout).metadata[b"vlaprobe.object_state"])
    rel, cols = features(outs["relative"]), json.loads(meta[b"vlaprobe.feature_names"])
    assert rel.shape[1] == len(cols)
    eef = np.stack(frames["proprio"].to_numpy())[:, :3]
    col = {n: i for i, n in enumerate(cols)}
    bowl = names.index("akita_black_bowl_1/x")
    cheese = names.index("cream_cheese_1/x")
    assert np.allclose(rel[:, col["akita_black_bowl_1-gripper/x"]], raw[:, bowl] - eef[:, 0], atol=1e-6)
    assert np.allclose(
        rel[:, col["|cream_cheese_1-gripper|"]],
        np.linalg.norm(raw[:, cheese : cheese + 3] - eef, axis=1),
        atol=1e-6,
    )
    assert np.allclose(
        rel[:, col["akita_black_bowl_1-cream_cheese_1/y"]], raw[:, bowl + 1] - raw[:, cheese + 1], atol=1e-6
    )
    joint = names.index("wooden_cabinet_1/wooden_cabinet_1_middle_level")
    assert np.allclose(
        rel[:, col["wooden_cabinet_1/wooden_cabinet_1_middle_level (rounded)"]],
        np.round(raw[:, joint] / 0.01) * 0.01,
        atol=1e-7,
    )
    # the goal layer of the drawer task: the gripper stands in for the carried object, the target is the
    # middle drawer's region site, the goal joint is that drawer's slide (rounded)
    goal, cols = (
        features(outs["goal"]),
        json.loads(pq.read_schema(outs["goal"]).metadata[b"vlaprobe.feature_names"]),
    )
    col = {n: i for i, n in enumerate(cols)}
    assert goal.shape[1] == len(cols) == 11
    target = raw[:, [names.index(f"goal/target/{c}") for c in "xyz"]]
    assert np.array_equal(goal[:, :4], np.zeros((len(goal), 4), np.float32))
    assert np.allclose(
        goal[:, col["target-carried/x"] : col["target-carried/z"] + 1], target - eef, atol=1e-6
    )
    assert np.allclose(goal[:, col["|target-carried|"]], np.linalg.norm(target - eef, axis=1), atol=1e-6)
    assert np.allclose(goal[:, col["goal_joint (rounded)"]], np.round(raw[:, joint] / 0.01) * 0.01, atol=1e-7)
    assert "goal/joint" not in [c.split(" ")[0] for c in json.loads(meta[b"vlaprobe.feature_names"])]
    progress = features(extract(tmp_path, rollout, {"name": "g", "kind": "progress"}))
    assert np.allclose(progress[:, 0], frames["t"].to_numpy() / frames["T"].to_numpy())
    ttg = features(extract(tmp_path, rollout, {"name": "tt", "kind": "time_to_go"}))
    assert np.allclose(ttg[:, 0] + progress[:, 0], 1.0)
    onehot = features(extract(tmp_path, rollout, {"name": "h", "kind": "task_onehot"}))
    assert onehot.shape[1] == 10 and np.all(onehot.sum(1) == 1)
    assert np.all(onehot[:, list_tasks("libero_goal").index("open_the_middle_drawer_of_the_cabinet")] == 1)


def test_a_baseline_shard_job_imports_no_pandas_and_writes_the_same_shard(rollout, tmp_path):
    # pyarrow's converters import pandas (0.3-0.4 s of a job that takes under a second); the shard's own
    # conversions go through vlaprobe.storage.arrow, and the shard is the in-process one's, byte for byte
    code = (
        "import sys, json; from vlaprobe.features import run_feature_shard; "
        "from vlaprobe.storage.contracts import check_feature_shard; kw = json.loads(sys.argv[1]); "
        "run_feature_shard(**kw); [check_feature_shard(o, kw['rollout']) for o in kw['outputs'].values()]; "
        "assert 'pandas' not in sys.modules, 'pandas was imported'"
    )
    for entry, layers in (
        ({"name": "p", "kind": "proprio"}, ["features"]),
        ({"name": "h", "kind": "task_onehot"}, ["features"]),
        ({"name": "o", "kind": "object_state"}, ["goal", "relative", "raw"]),
    ):
        outs = {la: str(tmp_path / f"sub_{entry['name']}_{la}.parquet") for la in layers}
        kwargs = dict(backbone=entry, rollout=str(rollout), outputs=outs, batch_size=5)
        subprocess.run([sys.executable, "-c", code, json.dumps(kwargs)], check=True)
        here = {la: str(tmp_path / f"here_{entry['name']}_{la}.parquet") for la in layers}
        run_feature_shard(entry, str(rollout), here, batch_size=5)
        for la in layers:
            assert open(outs[la], "rb").read() == open(here[la], "rb").read(), (entry["kind"], la)


def test_random_projection_is_a_seeded_gaussian_projection_of_pixels(rollout, tmp_path):
    entry = {"name": "rp", "kind": "random_projection", "dim": 16, "seed": 3}
    a = features(extract(tmp_path, rollout, entry, batch_size=4))
    frames = pl.read_parquet(rollout, columns=["image"])
    pixels = np.stack([decode_png(b) for b in frames["image"]]).reshape(len(frames), -1) / 255.0
    W = make_backbone(entry).matrix(pixels.shape[1]).astype(np.float64)
    assert abs(W.std() * 4 - 1) < 0.01  # N(0, 1/dim)
    assert np.allclose(a, pixels @ W, rtol=1e-4, atol=1e-4)
    again = tmp_path / "again"
    again.mkdir()
    assert np.array_equal(a, features(extract(again, rollout, entry, batch_size=4)))  # same run, same bits
    assert np.allclose(a, features(extract(again, rollout, entry, batch_size=7)), rtol=1e-5, atol=1e-4)
    c = features(extract(tmp_path, rollout, {**entry, "name": "rp2", "seed": 4}))
    assert not np.allclose(a, c)


def test_feature_contract_catches_misaligned_shards(rollout, tmp_path):
    out = extract(tmp_path, rollout, {"name": "p", "kind": "proprio"})
    other = tmp_path / "other.parquet"
    pq.write_table(pq.read_table(out).slice(1), other)
    with pytest.raises(ContractError, match="rows"):
        check_feature_shard(other, rollout)


def test_unknown_backbone_kind_fails_at_config_validation(tiny_config):
    import yaml

    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["backbones"] = [{"name": "x", "kind": "dinov3"}]
    with pytest.raises(ConfigError) as err:
        validate_config(cfg)
    assert "unknown backbone kind 'dinov3'" in str(err.value)
    assert all(k in str(err.value) for k in BACKBONE_KINDS)
    cfg["backbones"] = [{"name": "x", "kind": "proprio", "dim": 3}]
    with pytest.raises(ConfigError, match="unknown option"):
        validate_config(cfg)
    cfg["backbones"] = [{"name": "x", "kind": "proprio"}, {"name": "x", "kind": "progress"}]
    with pytest.raises(ConfigError, match="unique"):
        validate_config(cfg)


def test_efficientnet_layers_shapes_and_determinism(rollout, tmp_path):
    entry = {"name": "eff", "kind": "efficientnet_lite0", "layers": ["blocks.3", "blocks.10", "head"]}
    outs = {layer: str(tmp_path / f"{layer}.parquet") for layer in entry["layers"]}
    run_feature_shard(entry, str(rollout), outs, batch_size=8, threads=2)
    dims = {layer: pq.read_schema(p).metadata[b"vlaprobe.dim"] for layer, p in outs.items()}
    assert dims == {"blocks.3": b"40", "blocks.10": b"112", "head": b"1280"}
    for p in outs.values():
        check_feature_shard(p, rollout)
    head = features(outs["head"])
    assert np.linalg.norm(head[0] - head[-1]) > 0  # the scene changed, so did the features
    again = {layer: str(tmp_path / f"again_{layer}.parquet") for layer in entry["layers"]}
    run_feature_shard(entry, str(rollout), again, batch_size=8, threads=2)
    assert all(np.array_equal(features(outs[k]), features(again[k])) for k in outs)
    alone = str(tmp_path / "alone.parquet")
    run_feature_shard({**entry, "layers": ["blocks.10"]}, str(rollout), {"blocks.10": alone}, batch_size=8)
    assert np.allclose(features(alone), features(outs["blocks.10"]), atol=1e-5)


def test_efficientnet_layers_match_forward_hooks_on_the_packaged_models_own_pass(rollout):
    """``blocks.N`` is block N's output and ``head`` the final convolution's activation, each mean-pooled: read
    by forward hooks during the library's own ``extract_features`` of the packaged model as shipped (batch
    norms unfolded, contiguous layout) on the same preprocessed batch. The backbone runs ``for_inference``'s
    folded, channels-last copy: the same function, at float rounding."""
    import torch

    from vlaprobe.encoders import packaged_efficientnet

    bb = make_backbone(
        {"name": "eff", "kind": "efficientnet_lite0", "layers": ["blocks.0", "blocks.7", "head"]}
    )
    frames = pq.read_table(rollout).slice(0, 6)
    got = bb.extract(frames)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in bb.load().modules())  # folded
    model = packaged_efficientnet()
    seen = {}

    def keep(i):
        def hook(module, inputs, output):
            seen[i] = output.mean((2, 3))  # returns None: the forward pass goes on unchanged

        return hook

    hooks = [model._blocks[i].register_forward_hook(keep(i)) for i in (0, 7)]
    try:
        with torch.inference_mode():
            head = model.extract_features(bb.image_batch(frames, IMAGENET_MEAN, IMAGENET_STD)).mean((2, 3))
    finally:
        for h in hooks:
            h.remove()
    for layer, want in (("blocks.0", seen[0]), ("blocks.7", seen[7]), ("head", head)):
        want = want.numpy()
        assert np.abs(got[layer] - want).max() <= 1e-5 * np.abs(want).max(), layer


def test_for_inference_refuses_a_training_model_and_a_folded_one():
    from vlaprobe.encoders import for_inference, load_efficientnet

    model = load_efficientnet()
    with pytest.raises(TypeError, match="not a batch norm"):
        for_inference(model)
    with pytest.raises(ValueError, match=r"model.eval\(\) first"):
        for_inference(model.train())


def test_for_inference_pads_inside_its_convolutions_and_relus_in_place_bit_for_bit(rollout):
    """The symmetric "same" paddings done by the convolutions and the in-place ReLU6 give the features of
    the same folded model with its explicit zero-padded copies and out-of-place ReLU6 put back, bit for bit;
    the stride-2 convolutions (one side padded more) keep theirs."""
    import copy

    import torch

    from vlaprobe.encoders import efficientnet_features, load_efficientnet

    fast = load_efficientnet()
    ref = copy.deepcopy(fast)
    inside = [m for m in ref.modules() if isinstance(m, torch.nn.Conv2d) and tuple(m.padding) != (0, 0)]
    kept = [m for m in ref.modules() if isinstance(getattr(m, "static_padding", None), torch.nn.ZeroPad2d)]
    assert len(inside) >= 10 and kept  # every stride-1 depthwise conv; the stem and the stride-2 ones
    assert all(m.static_padding.padding[0] != m.static_padding.padding[1] for m in kept)
    for m in inside:
        p = (m.padding[1], m.padding[1], m.padding[0], m.padding[0])
        m.padding, m.static_padding = (0, 0), torch.nn.ZeroPad2d(p)
    relus = [m for m in ref.modules() if isinstance(m, torch.nn.ReLU6)]
    assert relus and all(m.inplace for m in relus)
    for m in relus:
        m.inplace = False
    bb = make_backbone(
        {"name": "eff", "kind": "efficientnet_lite0", "layers": ["blocks.0", "blocks.7", "head"]}
    )
    x = bb.image_batch(pq.read_table(rollout).slice(0, 6), IMAGENET_MEAN, IMAGENET_STD)
    got, want = (efficientnet_features(m, x, bb.layers) for m in (fast, ref))
    for layer in bb.layers:
        assert np.array_equal(got[layer], want[layer]), layer


def test_efficientnet_bad_layers_fail_clearly():
    with pytest.raises(ValueError, match="'head' or 'blocks.N'"):
        make_backbone({"name": "e", "kind": "efficientnet_lite0", "layers": ["stem"]})
    with pytest.raises(ValueError, match="out of range"):
        make_backbone({"name": "e", "kind": "efficientnet_lite0", "layers": ["blocks.99"]}).load()


def test_cli_features_matches_the_library(rollout, tmp_path, root):
    import subprocess
    import sys

    import yaml

    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "suite": "libero_goal",
                "tasks": ["open_the_middle_drawer_of_the_cabinet"],
                "backbones": [{"name": "rp", "kind": "random_projection", "dim": 8}],
                "features": {"batch_size": 4},
                "probes": {"splits": ["demo"]},
            }
        )
    )
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "vlaprobe.cli",
            "features",
            "--config",
            str(cfg),
            "--backbone",
            "rp",
            "--rollout",
            str(rollout),
            "--out-dir",
            str(tmp_path / "cli"),
        ],
        capture_output=True,
        text=True,
        cwd=root,
    )
    assert res.returncode == 0, res.stderr
    lib = tmp_path / "lib.parquet"
    run_feature_shard(
        {"name": "rp", "kind": "random_projection", "dim": 8},
        str(rollout),
        {"features": str(lib)},
        batch_size=4,
    )
    assert np.array_equal(features(tmp_path / "cli" / "features.parquet"), features(lib))
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "vlaprobe.cli",
            "features",
            "--config",
            str(cfg),
            "--backbone",
            "nope",
            "--rollout",
            str(rollout),
            "--out-dir",
            str(tmp_path / "x"),
        ],
        capture_output=True,
        text=True,
        cwd=root,
    )
    assert bad.returncode == 2 and "no backbone named 'nope'" in bad.stderr
