"""The real LeRobot Pi0.5 code on a tiny random checkpoint built locally: loading and its refusals, seeded and
batched chunk sampling, every feature layer, and one value-guided online episode on LIBERO.

Runs in the `vla` environment (Python >= 3.12, `pip install -e '.[vla,test]'`); skipped where LeRobot is not
installed, unless VLAPROBE_REQUIRE_VLA=1 (CI's second environment), where a missing LeRobot fails.
"""

from __future__ import annotations

import os

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest

if os.environ.get("VLAPROBE_REQUIRE_VLA") != "1":
    pytest.importorskip("lerobot", reason="the `vla` extra (LeRobot 0.6.1, Python >= 3.12) is not installed")

from vla_tiny import DEPTH, WIDTH, build_tiny_pi05, tiny_pi05_arch  # noqa: E402

from vlaprobe import seeds  # noqa: E402
from vlaprobe.backbones import ModelNotFoundError, make_backbone  # noqa: E402
from vlaprobe.policies import EpisodeContext, make_policy  # noqa: E402
from vlaprobe.policies.lerobot_vla import RandomWeightsError, VLAConfig, load_vla  # noqa: E402

TASK = "open_the_middle_drawer_of_the_cabinet"
CAMS = ["agentview", "robot0_eye_in_hand"]


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    """A tiny random Pi0.5 checkpoint with two cameras; the tiny architecture stays patched while loading."""
    with tiny_pi05_arch():
        yield build_tiny_pi05(tmp_path_factory.mktemp("pi05") / "tiny_pi05", cameras=2)


@pytest.fixture(scope="module")
def obs(env_factory):
    env = env_factory(TASK, cameras=tuple(CAMS))
    return env.reset(0, 7)


def policy(tiny_dir, cameras=CAMS):
    p = make_policy("pi05", TASK, model=str(tiny_dir), cameras=cameras)
    p.reset(EpisodeContext("libero_goal", TASK, "open the middle drawer of the cabinet", 0, 123))
    return p


def test_chunks_are_seeded_explicit_and_batched(tiny_dir, obs):
    import torch

    p = policy(tiny_dir)
    torch.manual_seed(0)
    a = p.sample_chunk(obs, seeds.generator(1))
    torch.manual_seed(1)  # the noise comes from the given generator, never from torch's global RNG
    b = p.sample_chunk(obs, seeds.generator(1))
    c = p.sample_chunk(obs, seeds.generator(2))
    assert a.shape == (10, 7) and np.isfinite(a).all()
    assert np.array_equal(a, b) and not np.allclose(a, c)
    rngs = lambda: [seeds.generator(seeds.candidate_seed(5, 0, k)) for k in range(4)]  # noqa: E731
    batched = p.sample_chunks(obs, rngs())
    single = np.stack([p.sample_chunk(obs, rng) for rng in rngs()])
    assert batched.shape == (4, 10, 7)
    np.testing.assert_allclose(batched, single, rtol=1e-4, atol=1e-5)
    assert len({round(float(x[0, 0]), 6) for x in batched}) == 4  # four distinct candidates
    g = p.greedy_chunk(obs)
    assert np.array_equal(g, p.greedy_chunk(obs))  # the standard decode is reproducible per (episode, step)
    # The unnormalised actions are the post-processor's: quantile bounds [-1, 1] map model outputs linearly.
    vla = load_vla(p.cfg)
    raw = vla.policy.predict_action_chunk(vla.batch([obs["images"]], obs["state"][None], [obs["instruction"]]),
                                          noise=torch.as_tensor(vla.noise(seeds.generator(1)))[None])
    np.testing.assert_allclose(a, raw[0].numpy(), rtol=1e-5, atol=1e-6)


def test_every_feature_layer_matches_lerobots_own_prefix_pass(tiny_dir, obs):
    import torch

    layers = ["vision", "vlm.0", f"vlm.{DEPTH - 1}", "vlm_final"]
    bb = make_backbone({"name": "pi05_tiny", "kind": "pi05", "model": str(tiny_dir), "layers": layers,
                        "cameras": CAMS})
    assert bb.columns == ("image", "proprio", "instruction", "image_robot0_eye_in_hand")
    vla = bb.load()
    batch = vla.batch([obs["images"]] * 2, np.stack([obs["state"]] * 2), [obs["instruction"], "turn on the stove"])
    feats = vla.features(batch, tuple(layers))
    assert feats["vision"].shape == (2, 2 * 48)  # one pooled SigLIP block per camera
    assert all(feats[la].shape == (2, WIDTH) for la in layers[1:])
    # vision ignores the instruction; the VLM layers read it (a goal swap moves them)
    assert np.allclose(feats["vision"][0], feats["vision"][1])
    assert not np.allclose(feats["vlm_final"][0], feats["vlm_final"][1])

    # Reference: the inputs of each VLM layer during LeRobot's own action sampling (its prefix pass).
    lm = vla.policy.model.paligemma_with_expert.paligemma.model.language_model
    seen: dict[int, torch.Tensor] = {}

    def keep(i):
        def hook(module, inputs, output):  # the first call is the prefix pass; returns None: output unchanged
            if i not in seen:
                seen[i] = (output[0] if i < 0 else inputs[0]).detach().clone()
        return hook

    hooks = [lm.layers[i].input_layernorm.register_forward_hook(keep(i)) for i in range(DEPTH)]
    hooks.append(lm.norm.register_forward_hook(keep(-1)))
    try:
        vla.policy.predict_action_chunk(batch, noise=torch.zeros(2, *vla.noise_shape))
    finally:
        for h in hooks:
            h.remove()
    pad = torch.cat([torch.ones(2, 16 * 2, dtype=torch.bool), batch["observation.language.attention_mask"]], dim=1)
    w = pad.unsqueeze(-1).float()
    pool = lambda h: ((h.float() * w).sum(1) / w.sum(1)).numpy()  # noqa: E731
    np.testing.assert_allclose(feats["vlm.0"], pool(seen[0]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats[f"vlm.{DEPTH - 1}"], pool(seen[DEPTH - 1]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats["vlm_final"], pool(seen[-1]), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="out of range"):
        make_backbone({"name": "x", "kind": "pi05", "model": str(tiny_dir), "layers": [f"vlm.{DEPTH}"]}).load()


def test_feature_shard_of_a_real_rollout(tiny_dir, rollout, tmp_path):
    from vlaprobe.features import run_feature_shard

    entry = {"name": "pi05_tiny", "kind": "pi05", "model": str(tiny_dir), "layers": ["vision", "vlm_final"]}
    outs = {la: str(tmp_path / f"{la}.parquet") for la in entry["layers"]}
    run_feature_shard(entry, str(rollout), outs, batch_size=5)
    n = pq.read_metadata(rollout).num_rows
    shard = pl.read_parquet(outs["vlm_final"])
    assert shard.height == n and len(shard["feature"][0]) == WIDTH
    assert pq.read_schema(outs["vision"]).metadata[b"vlaprobe.dim"] == b"48"
    again = {la: str(tmp_path / f"again_{la}.parquet") for la in entry["layers"]}
    run_feature_shard(entry, str(rollout), again, batch_size=n)  # batch size does not change features
    np.testing.assert_allclose(np.stack(pl.read_parquet(again["vlm_final"])["feature"].to_numpy()),
                               np.stack(shard["feature"].to_numpy()), rtol=1e-4, atol=1e-5)


def test_loading_never_downloads_and_refuses_random_weights(tiny_dir, tmp_path):
    import shutil

    with pytest.raises(ModelNotFoundError, match="no LeRobot checkpoint"):
        load_vla(VLAConfig(kind="pi05", model=str(tmp_path / "absent")))
    with pytest.raises(ModelNotFoundError, match="never downloads"):
        load_vla(VLAConfig(kind="pi05", model="lerobot/pi05_libero_not_cached"))
    broken = tmp_path / "no_weights"
    shutil.copytree(tiny_dir, broken)
    (broken / "model.safetensors").unlink()
    with pytest.raises(RandomWeightsError, match="refusing a randomly initialised model"):
        load_vla(VLAConfig(kind="pi05", model=str(broken)))
    assert load_vla(VLAConfig(kind="pi05", model=str(broken), allow_random_weights=True)).chunk_size == 10
    with pytest.raises(ValueError, match="2 image features"):
        load_vla(VLAConfig(kind="pi05", model=str(tiny_dir), cameras=("a", "b", "c")))


def test_value_guided_online_episode_with_pi05(tiny_dir, rollout, tmp_path):
    """Pi0.5 as the online policy and a probe on its own vlm_final features: one short value episode."""
    from vlaprobe.features import run_feature_shard
    from vlaprobe.online import OnlineJob, run_online_job
    from vlaprobe.probes import RidgeProbe

    entry = {"name": "pi05_tiny", "kind": "pi05", "model": str(tiny_dir), "layers": ["vlm_final"]}
    feats = str(tmp_path / "f.parquet")
    run_feature_shard(entry, str(rollout), {"vlm_final": feats})
    X = np.stack(pl.read_parquet(feats)["feature"].to_numpy())
    y = pl.read_parquet(rollout, columns=["progress"])["progress"].to_numpy()
    probe = RidgeProbe(cv=2).fit(X, y, np.arange(len(y)) % 4)
    np.savez(tmp_path / "probe.npz", **probe.state())
    job = OnlineJob(family="f", server="s1", server_seed=1111, suite="libero_goal", task=TASK, strategy="value",
                    episodes=1, K=3, h=5, policy="pi05", policy_options={"model": str(tiny_dir)}, height=64,
                    width=64, max_steps=15, settle_steps=2,
                    probe={"backbone": entry, "layer": "vlm_final", "path": str(tmp_path / "probe.npz")})
    runs = []
    for i in range(2):  # twice: the episode reproduces exactly
        run_online_job(job, str(tmp_path / f"ep{i}.parquet"), str(tmp_path / f"rp{i}.parquet"))
        runs.append((pl.read_parquet(tmp_path / f"ep{i}.parquet"), pl.read_parquet(tmp_path / f"rp{i}.parquet")))
    (ep, rp), (ep2, rp2) = runs
    assert ep.height == 1 and ep["steps"][0] == 15 and ep["replans"][0] == 3
    assert rp["chosen"].to_list() == rp2["chosen"].to_list() and all(0 <= k < 3 for k in rp["chosen"])
    assert all(len(s) == 3 and len(set(s)) == 3 for s in rp["scores"].to_list())  # distinct probe scores
    assert rp["scores"].to_list() == rp2["scores"].to_list()
    assert ep["features_s"][0] > 0 and ep["policy_s"][0] > 0
