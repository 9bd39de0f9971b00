"""The learned imitation policy on tiny data: seeded flow-matching training on a real rollout shard and its
EfficientNet-Lite0 features, checkpoint round trip, the VLA sampling contract on a live LIBERO observation,
its representation as a backbone, and refusals of a missing or mismatched checkpoint."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from vlaprobe import seeds
from vlaprobe.features import run_feature_shard
from vlaprobe.learned import (
    CheckpointError,
    Dims,
    LearnedPolicyConfig,
    ObservationEncoder,
    chunk_targets,
    load_demonstrations,
    load_model,
    train_policy,
)
from vlaprobe.policies import EpisodeContext, make_policy

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

TASK = "open_the_middle_drawer_of_the_cabinet"
TINY = LearnedPolicyConfig(
    chunk_size=4,
    width=32,
    depth=2,
    head_width=32,
    head_depth=2,
    time_dim=8,
    ode_steps=4,
    epochs=3,
    batch_size=8,
    seed=3,
)


@pytest.fixture(scope="module")
def demos(rollout, tmp_path_factory):
    """The shared drawer shard (12 steps, no success: every episode taken) with its EfficientNet head shard."""
    head = tmp_path_factory.mktemp("learned") / "head.parquet"
    run_feature_shard(
        {"name": "efficientnet_lite0", "kind": "efficientnet_lite0", "layers": ["head"]},
        str(rollout),
        {"head": str(head)},
        batch_size=16,
        threads=1,
    )
    with pytest.raises(ValueError, match="no successful episode"):
        load_demonstrations([str(rollout)], {"head": [str(head)]}, 4, ObservationEncoder(("head",)))
    return load_demonstrations(
        [str(rollout)], {"head": [str(head)]}, 4, ObservationEncoder(("head",)), only_successful=False
    )


@pytest.fixture(scope="module")
def checkpoint(demos, tmp_path_factory):
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    train_policy(demos, TINY, threads=1).save(path)
    return path


def test_demonstrations_pair_each_frame_with_the_actions_that_followed(demos, rollout):
    table = pq.read_table(rollout, columns=["episode_id", "action", "proprio"]).to_pydict()
    assert demos.inputs.shape == (len(table["action"]), 1280 + 15 + 384)
    assert demos.dims == Dims(image=1280, proprio=15, text=384)
    first = [i for i, e in enumerate(table["episode_id"]) if e == table["episode_id"][0]]
    actions = np.asarray([table["action"][i] for i in first], np.float32)
    np.testing.assert_array_equal(demos.chunks[: len(first)], chunk_targets(actions, 4))
    np.testing.assert_array_equal(demos.chunks[len(first) - 1], np.repeat(actions[-1:], 4, axis=0))  # padded
    np.testing.assert_array_equal(
        demos.inputs[: len(first), 1280:1295], np.asarray([table["proprio"][i] for i in first])
    )


def test_training_rows_are_what_the_policy_sees_live(demos, rollout):
    """A demonstration row (from the feature stage's EfficientNet shard, batched over PNG frames) equals the
    row the policy builds from that frame as a live observation (one image, no PNG): training and acting
    see the same inputs."""
    from vlaprobe.storage.frames import decode_png

    table = pq.read_table(rollout, columns=["image", "proprio", "instruction", "t"]).to_pydict()
    encoder = ObservationEncoder(("head",))
    for i in (0, 5, len(table["t"]) - 1):
        obs = {
            "images": {"agentview": decode_png(table["image"][i])},
            "proprio": np.asarray(table["proprio"][i]),
            "instruction": table["instruction"][i],
            "t": table["t"][i],
        }
        np.testing.assert_allclose(encoder.observation(obs)[0], demos.inputs[i], rtol=1e-4, atol=1e-4)


def test_training_is_seeded_and_the_checkpoint_reloads_to_the_same_chunks(demos, checkpoint):
    again = train_policy(demos, TINY, threads=1)
    loaded = load_model(checkpoint, "test")
    for (k, a), b in zip(again.net.state_dict().items(), loaded.net.state_dict().values()):
        assert torch.equal(a, b), k  # the same seed and data give the same weights, bit for bit
    curve = loaded.metadata["curve"]
    assert len(curve) == TINY.epochs and np.all(np.isfinite(curve))
    data = loaded.metadata["data"]
    assert data["frames"] == len(demos.inputs) and data["tasks"] == {TASK: len(demos.episodes)} == {
        TASK: data["episodes"]
    }
    other = train_policy(demos, LearnedPolicyConfig(**{**TINY.__dict__, "seed": 4}), threads=1)
    assert not torch.equal(other.net.trunk[0][0].weight, loaded.net.trunk[0][0].weight)
    noise = np.random.default_rng(0).standard_normal((3, 4, 7)).astype(np.float32)
    np.testing.assert_array_equal(
        again.sample(demos.inputs[:1], noise), loaded.sample(demos.inputs[:1], noise)
    )


def test_the_policy_keeps_the_vla_sampling_contract(checkpoint, env_factory):
    env = env_factory(TASK)
    obs = env.reset(0, 9)
    p = make_policy("learned", TASK, checkpoint=str(checkpoint), temperature=0.5)
    p.reset(EpisodeContext("libero_goal", TASK, obs["instruction"], 0, 77))
    assert p.chunk_size == 4
    rngs = lambda: [seeds.generator(seeds.candidate_seed(77, 0, k)) for k in range(4)]  # noqa: E731
    batched = p.sample_chunks(obs, rngs())
    single = np.stack([p.sample_chunk(obs, rng) for rng in rngs()])
    assert batched.shape == (4, 4, 7) and len({float(c[0, 0]) for c in batched}) == 4
    np.testing.assert_allclose(batched, single, rtol=1e-5, atol=1e-6)
    greedy = p.greedy_chunk(obs)
    assert np.array_equal(greedy, p.greedy_chunk(obs))
    draw = p.sample_chunks(
        obs, [seeds.generator(77, seeds.STREAM_GREEDY_NOISE, int(obs["t"]))], temperature=1.0
    )[0]
    assert np.array_equal(greedy, draw)  # greedy is one standard draw, seeded by (episode, step)
    # the temperature scales the candidates' noise: at 0 every candidate is the noise-free decode
    flat = p.sample_chunks(obs, rngs(), temperature=0.0)
    assert np.allclose(flat, flat[0]) and not np.allclose(flat[0], batched[0])
    # a chunk is the model's ODE solve from exactly that noise, on the observation's encoder row
    noise = seeds.generator(seeds.candidate_seed(77, 0, 0)).standard_normal(
        (4, 7), dtype=np.float32
    ) * np.float32(0.5)
    row = ObservationEncoder(("head",)).observation(obs)
    np.testing.assert_allclose(
        batched[0], load_model(checkpoint, "t").sample(row, noise[None])[0], rtol=1e-5, atol=1e-6
    )


def test_backbone_layers_are_what_the_model_computes(checkpoint, rollout, tmp_path):
    import torch.nn.functional as F

    entry = {
        "name": "learned",
        "kind": "learned_policy",
        "checkpoint": str(checkpoint),
        "layers": ["input", "trunk.0", "trunk.1", "final"],
    }
    outs = {layer: str(tmp_path / f"{layer}.parquet") for layer in entry["layers"]}
    run_feature_shard(entry, str(rollout), outs, batch_size=8, threads=1)
    feats = {
        k: np.stack(pq.read_table(v).column("feature").to_numpy(zero_copy_only=False))
        for k, v in outs.items()
    }
    model = load_model(checkpoint, "t")
    sd = {k: v.numpy() for k, v in model.net.state_dict().items()}
    # by hand from the weights: standardised input, two GELU layers, layer norm
    x = feats["input"]
    h0 = F.gelu(torch.from_numpy(x @ sd["trunk.0.0.weight"].T + sd["trunk.0.0.bias"])).numpy()
    h1 = F.gelu(torch.from_numpy(h0 @ sd["trunk.1.0.weight"].T + sd["trunk.1.0.bias"])).numpy()
    fin = F.layer_norm(
        torch.from_numpy(h1),
        (32,),
        torch.from_numpy(sd["final_norm.weight"]),
        torch.from_numpy(sd["final_norm.bias"]),
    ).numpy()
    np.testing.assert_allclose(feats["trunk.0"], h0, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(feats["trunk.1"], h1, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(feats["final"], fin, rtol=1e-4, atol=1e-4)
    # the input layer is the standardised row of the frame's EfficientNet head, proprio and instruction
    table = pq.read_table(rollout, columns=["proprio"]).to_pydict()
    raw = x * model.inputs.std + model.inputs.mean
    np.testing.assert_allclose(raw[:, 1280:1295], np.asarray(table["proprio"]), rtol=1e-5, atol=1e-5)
    assert pq.read_schema(outs["final"]).metadata[b"vlaprobe.dim"] == b"32"


def test_missing_or_mismatched_checkpoints_are_refused_naming_them(checkpoint, tmp_path, tiny_config):
    import yaml

    from vlaprobe.config import ConfigError, validate_config

    missing = tmp_path / "nope.pt"
    with pytest.raises(CheckpointError, match=f"no learned-policy checkpoint at '{missing}'"):
        load_model(missing, "policy learned")
    other = tmp_path / "other.pt"
    torch.save({"weights": 1}, other)
    with pytest.raises(CheckpointError, match=f"'{other}' is not a vlaprobe.learned_policy/1 checkpoint"):
        make_policy("learned", TASK, checkpoint=str(other)).chunk_size
    with pytest.raises(CheckpointError, match="was trained on inputs .* but is fed"):
        load_model(checkpoint, "t", expect=Dims(image=112, proprio=15, text=384))
    with pytest.raises(ValueError, match="option `checkpoint`"):
        make_policy("learned", TASK)
    with pytest.raises(ValueError, match=r"reset\(\) it with the episode"):
        make_policy("learned", TASK, checkpoint=str(checkpoint)).greedy_chunk({"t": 0, "images": {}})
    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["backbones"].append(
        {"name": "learned", "kind": "learned_policy", "checkpoint": str(checkpoint), "layers": ["trunk.2"]}
    )
    with pytest.raises(ConfigError, match=r"backbone 'learned': trunk.2 out of range: trunk.0..trunk.1"):
        validate_config(cfg)


def test_rescue_branches_of_the_learned_policy_render_what_it_reads(checkpoint, env_factory):
    """The scorer diagnostic's rescue branches run the learned policy, which reads the camera: every greedy
    step after a physics-only prefix renders its observation first (as online episodes do)."""
    from vlaprobe.online.rescue import rescue_table

    env = env_factory(TASK, max_steps=15)
    table = rescue_table(
        "libero_goal",
        TASK,
        n_init=1,
        K=2,
        h=4,
        points=(0.0,),
        policy="learned",
        checkpoint=str(checkpoint),
        env=env,
    )
    row = table.row(0, named=True)
    assert table.height == 1 and not row["greedy_success"] and row["greedy_steps"] == 15
    assert row["replan"] == 0 and row["outcomes"] == [False, False]


def test_the_same_seed_gives_the_same_episode(checkpoint, env_factory):
    """Two rollouts of the learned policy with one seed are the same episode, action for action (its noise is
    all seeded: greedy by (episode, step), sampled chunks by (episode, chunk))."""
    from vlaprobe.rollouts import run_episode

    env = env_factory(TASK, max_steps=15)  # the rescue test's env
    policy = make_policy("learned", TASK, checkpoint=str(checkpoint))  # one policy: each episode resets it
    runs = [
        run_episode(
            env,
            policy,
            suite="libero_goal",
            task=TASK,
            base_seed=5,
            episode_index=1,
            replan_every=4,
            mode=mode,
        )
        for mode in ("greedy", "sample", "greedy", "sample")
    ]
    actions = [np.asarray(r.frames["action"]) for r in runs]
    assert actions[0].shape == (15, 7)
    actions = [actions[0], actions[2], actions[1], actions[3]]  # greedy, greedy, sample, sample
    assert np.array_equal(actions[0], actions[1]) and np.array_equal(actions[2], actions[3])
    assert not np.allclose(actions[0], actions[2])  # sampled chunks are other draws than greedy's
