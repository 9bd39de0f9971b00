"""The real LeRobot Pi0.5 and SmolVLA code on tiny random checkpoints built locally: loading and its refusals,
seeded and batched chunk sampling, every feature layer against LeRobot's own prefix pass, feature shards of a
real rollout, and one value-guided Pi0.5 online episode on LIBERO.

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

from vlaprobe import seeds  # noqa: E402
from vlaprobe.backbones import ModelNotFoundError, make_backbone  # noqa: E402
from vlaprobe.policies import EpisodeContext, make_policy  # noqa: E402
from vlaprobe.vla import RandomWeightsError, VLAConfig, load_vla  # noqa: E402
from vlaprobe.vla.tiny import DEPTH, WIDTH, build_tiny_pi05, build_tiny_smolvla, tiny_pi05_arch  # noqa: E402

pytestmark = pytest.mark.vla  # the module's tier: needs the vla extra (LeRobot, Python 3.12)

TASK = "open_the_middle_drawer_of_the_cabinet"
CAMS = ["agentview", "robot0_eye_in_hand"]


BUILDERS = {"pi05": build_tiny_pi05, "smolvla": build_tiny_smolvla}
# LeRobot's own variant table, taken before the tiny architecture patches it.
_LEROBOT_GEMMA_CONFIG = __import__("lerobot.policies.pi05.modeling_pi05", fromlist=["x"]).get_gemma_config


@pytest.fixture(scope="module", autouse=True)
def tiny_arch():
    """Pi0.5's tiny architecture stays patched while its checkpoints are built and loaded."""
    with tiny_pi05_arch():
        yield


@pytest.fixture(scope="module", params=sorted(BUILDERS))
def tiny(request, tmp_path_factory):
    """(kind, directory) of a tiny random checkpoint with two cameras."""
    kind = request.param
    return kind, BUILDERS[kind](tmp_path_factory.mktemp(kind) / f"tiny_{kind}", cameras=2)


@pytest.fixture(scope="module")
def tiny_dir(tmp_path_factory):
    """The tiny Pi0.5 of the online test (one camera, as the rollout fixture renders)."""
    return build_tiny_pi05(tmp_path_factory.mktemp("pi05_online") / "tiny_pi05", cameras=1)


@pytest.fixture(scope="module")
def obs(env_factory):
    env = env_factory(TASK, cameras=tuple(CAMS))
    return env.reset(0, 7)


def test_chunks_are_seeded_explicit_and_batched(tiny, obs):
    import torch

    kind, directory = tiny
    p = make_policy(kind, TASK, model=str(directory), cameras=CAMS)
    p.reset(EpisodeContext("libero_goal", TASK, "open the middle drawer of the cabinet", 0, 123))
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
    # A chunk is LeRobot's own decode of exactly that noise, unnormalised by the checkpoint's post-processor.
    vla = load_vla(p.cfg)
    raw = vla.policy.predict_action_chunk(
        vla.batch([obs["images"]], obs["state"][None], [obs["instruction"]]),
        noise=torch.as_tensor(vla.noise(seeds.generator(1)))[None],
    )
    np.testing.assert_allclose(a, vla.post(raw)[0].numpy(), rtol=1e-5, atol=1e-6)
    assert not np.allclose(a, p.sample_chunks(obs, [seeds.generator(1)], temperature=0.5)[0])


def test_the_tokenized_prompt_is_the_checkpoints_prompt(tiny, obs):
    """Both prompt styles, written out by hand from openpi's and SmolVLA's formats: Pi0.5 reads the task and the
    quantile-normalised state in 256 bins ("Task: ..., State: ...;\\nAction: "), SmolVLA the task and a newline.
    Our batch's tokens are that string through the checkpoint's own tokenizer."""
    from transformers import AutoTokenizer

    from vlaprobe.vla.tiny import quantile_stats

    kind, directory = tiny
    vla = load_vla(VLAConfig(kind=kind, model=str(directory), cameras=tuple(CAMS)))
    instruction = "open the middle drawer of the cabinet"
    batch = vla.batch([obs["images"]], obs["state"][None], [instruction])
    if kind == "pi05":
        q = quantile_stats()["observation.state"]
        norm = 2 * (obs["state"][:8].astype(np.float32) - q["q01"]) / (q["q99"] - q["q01"]) - 1
        bins = np.digitize(norm, bins=np.linspace(-1, 1, 257)[:-1]) - 1
        assert 0 < bins.min() and bins.max() < 255  # the state sits inside the bins, not at a clipped edge
        expected, tokenizer = (
            f"Task: {instruction}, State: {' '.join(map(str, bins))};\nAction: ",
            directory / "tokenizer",
        )
    else:
        expected, tokenizer = f"{instruction}\n", directory / "vlm"
    ids = AutoTokenizer.from_pretrained(str(tokenizer))(expected)["input_ids"]
    tokens, mask = (
        batch["observation.language.tokens"][0],
        batch["observation.language.attention_mask"][0].bool(),
    )
    assert tokens[mask].tolist() == ids
    other = vla.batch([obs["images"]], obs["state"][None] + 0.05, [instruction])[
        "observation.language.tokens"
    ][0]
    assert (other.tolist() != tokens.tolist()) == (kind == "pi05")  # only Pi0.5's prompt carries the state


def test_every_feature_layer_matches_lerobots_own_prefix_pass(tiny, obs):
    import torch

    kind, directory = tiny
    layers = ["vision", "vlm.0", f"vlm.{DEPTH - 1}", "vlm_final"]
    bb = make_backbone(
        {"name": f"{kind}_tiny", "kind": kind, "model": str(directory), "layers": layers, "cameras": CAMS}
    )
    assert bb.columns == ("image", "proprio", "instruction", "image_robot0_eye_in_hand")
    vla = bb.load()
    batch = vla.batch(
        [obs["images"]] * 2, np.stack([obs["state"]] * 2), [obs["instruction"], "turn on the stove"]
    )
    feats = vla.features(batch, tuple(layers))
    assert feats["vision"].shape == (2, 2 * 48)  # one pooled SigLIP block per camera
    assert all(feats[la].shape == (2, WIDTH) for la in layers[1:])
    # vision ignores the instruction; the VLM layers read it (a goal swap moves them)
    assert np.allclose(feats["vision"][0], feats["vision"][1])
    assert not np.allclose(feats["vlm_final"][0], feats["vlm_final"][1])

    # Reference: the inputs of each VLM layer during LeRobot's own action sampling (its prefix pass), pooled
    # over the valid tokens of LeRobot's own prefix embedding.
    model = vla.policy.model
    tokens, masks = batch["observation.language.tokens"], batch["observation.language.attention_mask"]
    if kind == "pi05":
        lm = model.paligemma_with_expert.paligemma.model.language_model
        pad = model.embed_prefix(*vla.policy._preprocess_images(batch), tokens, masks)[1]
    else:
        lm = model.vlm_with_expert.get_vlm_model().text_model
        pad = model.embed_prefix(
            *vla.policy.prepare_images(batch), tokens, masks, state=vla.policy.prepare_state(batch)
        )[1]
    seen: dict[int, torch.Tensor] = {}

    def keep(i):
        def hook(module, inputs, output):  # the first call is the prefix pass; returns None: output unchanged
            if i not in seen:
                value = (
                    inputs[0] if i >= 0 else output[0] if isinstance(output, tuple) else output
                )  # Pi0.5: (x, gate)
                seen[i] = value.detach().clone()

        return hook

    hooks = [lm.layers[i].input_layernorm.register_forward_hook(keep(i)) for i in range(DEPTH)]
    hooks.append(lm.norm.register_forward_hook(keep(-1)))
    try:
        vla.policy.predict_action_chunk(batch, noise=torch.zeros(2, *vla.noise_shape))
    finally:
        for h in hooks:
            h.remove()
    w = pad.unsqueeze(-1).float()
    pool = lambda h: ((h.float() * w).sum(1) / w.sum(1)).numpy()  # noqa: E731
    np.testing.assert_allclose(feats["vlm.0"], pool(seen[0]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats[f"vlm.{DEPTH - 1}"], pool(seen[DEPTH - 1]), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(feats["vlm_final"], pool(seen[-1]), rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="out of range"):
        make_backbone(
            {"name": "x", "kind": kind, "model": str(directory), "layers": [f"vlm.{DEPTH}"], "cameras": CAMS}
        ).load()


def test_feature_shard_of_a_real_rollout(tiny, rollout, tmp_path):
    from vlaprobe.features import run_feature_shard

    kind, _ = tiny
    directory = BUILDERS[kind](
        tmp_path / f"one_camera_{kind}", cameras=1
    )  # the rollout renders agentview only
    entry = {"name": f"{kind}_tiny", "kind": kind, "model": str(directory), "layers": ["vision", "vlm_final"]}
    outs = {la: str(tmp_path / f"{la}.parquet") for la in entry["layers"]}
    run_feature_shard(entry, str(rollout), outs, batch_size=5)
    n = pq.read_metadata(rollout).num_rows
    shard = pl.read_parquet(outs["vlm_final"])
    assert shard.height == n and len(shard["feature"][0]) == WIDTH
    assert pq.read_schema(outs["vision"]).metadata[b"vlaprobe.dim"] == b"48"
    again = {la: str(tmp_path / f"again_{la}.parquet") for la in entry["layers"]}
    run_feature_shard(entry, str(rollout), again, batch_size=n)  # batch size does not change features
    np.testing.assert_allclose(
        np.stack(pl.read_parquet(again["vlm_final"])["feature"].to_numpy()),
        np.stack(shard["feature"].to_numpy()),
        rtol=1e-4,
        atol=1e-5,
    )


def test_loading_never_downloads_and_refuses_random_weights(tiny, tmp_path):
    import shutil

    from safetensors.torch import load_file, save_file

    kind, directory = tiny
    with pytest.raises(ModelNotFoundError, match="no LeRobot checkpoint"):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=str(tmp_path / "absent")))
    with pytest.raises(ModelNotFoundError, match="never downloads"):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=f"lerobot/{kind}_libero_not_cached"))
    no_file = tmp_path / "no_weights"
    shutil.copytree(directory, no_file)
    (no_file / "model.safetensors").unlink()
    with pytest.raises(RandomWeightsError, match="refusing a randomly initialised model"):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=str(no_file)))
    assert (
        load_vla(
            VLAConfig(kind=kind, cameras=tuple(CAMS), model=str(no_file), allow_random_weights=True)
        ).chunk_size
        == 10
    )
    partial = tmp_path / "partial"  # a checkpoint lacking one tensor would load partly random
    shutil.copytree(directory, partial)
    state = load_file(partial / "model.safetensors")
    state.pop(sorted(k for k in state if "action_out_proj" in k)[0])
    save_file(state, partial / "model.safetensors")
    with pytest.raises(RandomWeightsError, match="did not load"):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=str(partial)))
    with pytest.raises(
        ValueError, match=r"missing \['agentview', 'robot0_eye_in_hand'\]; not read by it: \['a'"
    ):
        load_vla(VLAConfig(kind=kind, model=str(directory), cameras=("a", "b", "c")))
    with pytest.raises(
        ValueError, match=r"missing \['robot0_eye_in_hand'\]"
    ):  # no wrist image padded as empty
        load_vla(VLAConfig(kind=kind, model=str(directory), cameras=("agentview",)))


def test_cameras_map_to_image_features_by_name(tmp_path, obs):
    """A checkpoint that lists its wrist image first still gets the wrist camera there; a feature name no
    LIBERO camera has is refused with the table of known names."""
    import json

    directory = build_tiny_pi05(tmp_path / "wrist_first", cameras=2, wrist_first=True)
    vla = load_vla(VLAConfig(kind="pi05", model=str(directory), cameras=tuple(CAMS)))
    assert vla.image_keys == ("observation.images.image2", "observation.images.image")
    raw = vla.raw_batch([obs["images"]], np.asarray([obs["state"]]), ["x"])
    for key, cam in (
        ("observation.images.image", "agentview"),
        ("observation.images.image2", "robot0_eye_in_hand"),
    ):
        want = obs["images"][cam].transpose(2, 0, 1).astype(np.float32) / 255.0
        np.testing.assert_array_equal(raw[key][0].numpy(), want)
    assert not np.array_equal(obs["images"]["agentview"], obs["images"]["robot0_eye_in_hand"])
    config = json.loads((directory / "config.json").read_text())
    config["input_features"]["observation.images.top_cam"] = config["input_features"].pop(
        "observation.images.image2"
    )
    (directory / "config.json").write_text(json.dumps(config))
    with pytest.raises(
        ValueError,
        match="'observation.images.top_cam' names no known LIBERO camera .*image2 -> robot0_eye_in_hand",
    ):
        load_vla(VLAConfig(kind="pi05", model=str(directory), cameras=tuple(CAMS), allow_random_weights=True))


def test_a_model_id_loads_from_its_cached_snapshot_only(tiny, tmp_path, monkeypatch):
    """A model id resolves to its snapshot in the local HF cache at the asked revision; a cached config
    without cached weights is refused, never completed from the hub."""
    import shutil

    import huggingface_hub.constants

    kind, directory = tiny
    cache = tmp_path / "hub"
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(cache))
    repo = cache / f"models--lab--tiny_{kind}"
    for rev, commit, weights in (("main", "a" * 40, True), ("v0", "b" * 40, False)):
        shutil.copytree(directory, repo / "snapshots" / commit)
        if not weights:
            (repo / "snapshots" / commit / "model.safetensors").unlink()
        (repo / "refs").mkdir(parents=True, exist_ok=True)
        (repo / "refs" / rev).write_text(commit)
    vla = load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=f"lab/tiny_{kind}"))
    assert vla.chunk_size == 10
    with pytest.raises(RandomWeightsError):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=f"lab/tiny_{kind}", revision="v0"))
    with pytest.raises(ModelNotFoundError, match="never downloads"):
        load_vla(VLAConfig(kind=kind, cameras=tuple(CAMS), model=f"lab/tiny_{kind}", revision="v1"))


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
    job = OnlineJob(
        family="f",
        server="s1",
        server_seed=1111,
        suite="libero_goal",
        task=TASK,
        strategy="value",
        episodes=1,
        K=3,
        h=5,
        policy="pi05",
        policy_options={"model": str(tiny_dir)},
        height=64,
        width=64,
        max_steps=15,
        settle_steps=2,
        probe={"backbone": entry, "layer": "vlm_final", "path": str(tmp_path / "probe.npz")},
    )
    runs = []
    for i in range(2):  # twice: the episode reproduces exactly
        run_online_job(job, str(tmp_path / f"ep{i}.parquet"), str(tmp_path / f"rp{i}.parquet"))
        runs.append(
            (pl.read_parquet(tmp_path / f"ep{i}.parquet"), pl.read_parquet(tmp_path / f"rp{i}.parquet"))
        )
    (ep, rp), (ep2, rp2) = runs
    assert ep.height == 1 and ep["steps"][0] == 15 and ep["replans"][0] == 3
    assert rp["chosen"].to_list() == rp2["chosen"].to_list() and all(0 <= k < 3 for k in rp["chosen"])
    assert all(len(s) == 3 and len(set(s)) == 3 for s in rp["scores"].to_list())  # distinct probe scores
    assert rp["scores"].to_list() == rp2["scores"].to_list()
    assert ep["features_s"][0] > 0 and ep["policy_s"][0] > 0


def test_config_refuses_images_the_checkpoint_was_not_trained_on(tiny, tiny_config):
    """Validation reads the checkpoint's image features (config.json, no weights): another image size, a
    camera it reads but the config does not give, or a render quality other than LIBERO's is refused for
    the policy and for a backbone; the matching config passes."""
    import copy
    import json

    from vlaprobe.config import ConfigError, load_yaml, validate_config

    kind, directory = tiny
    n = json.loads((directory / "config.json").read_text())["input_features"]["observation.images.image"][
        "shape"
    ][-1]
    base = load_yaml(tiny_config)
    base["sim"] = {**base["sim"], "render_quality": "libero", "cameras": CAMS, "height": n, "width": n}
    base["policy"] = {"name": kind, "model": str(directory), "cameras": CAMS}
    validate_config(copy.deepcopy(base))
    for change, match in (
        ({"sim": {"height": n + 8, "width": n + 8}}, f"trained on {n}x{n} images .*renders {n + 8}x{n + 8}"),
        ({"policy": {"cameras": CAMS[:1]}}, r"missing \['robot0_eye_in_hand'\]"),
        ({"sim": {"render_quality": "fast"}}, "LIBERO's own rendering"),
    ):
        cfg = copy.deepcopy(base)
        for section, values in change.items():
            cfg[section].update(values)
        with pytest.raises(ConfigError, match=f"policy: .*{match}"):
            validate_config(cfg)
    cfg = copy.deepcopy(base)
    cfg["policy"] = {"name": "scripted_expert"}
    cfg["sim"]["height"] = cfg["sim"]["width"] = n + 8
    cfg["backbones"] = cfg["backbones"] + [
        {"name": "vla", "kind": kind, "model": str(directory), "cameras": CAMS}
    ]
    with pytest.raises(ConfigError, match=rf"backbones\[vla\]: .*trained on {n}x{n}"):
        validate_config(cfg)
    # Layer depth from config.json alone: Pi0.5's PaliGemma variant (LeRobot's table: 18 layers, the tiny
    # architecture patch is a test-only change the config cannot see), SmolVLA's num_vlm_layers (3 here).
    top = {"pi05": 18, "smolvla": DEPTH}[kind]
    cfg["sim"]["height"] = cfg["sim"]["width"] = n
    cfg["backbones"][-1]["layers"] = [f"vlm.{top - 1}", "vlm_final"]
    validate_config(copy.deepcopy(cfg))
    cfg["backbones"][-1]["layers"] = [f"vlm.{top}"]
    with pytest.raises(
        ConfigError, match=rf"backbones: backbone 'vla': vlm.{top} out of range: vlm.0..vlm.{top - 1}"
    ):
        validate_config(cfg)


def test_config_time_gemma_depths_are_lerobots():
    from vlaprobe.vla.pi05 import GEMMA_DEPTH

    assert {v: _LEROBOT_GEMMA_CONFIG(v).depth for v in GEMMA_DEPTH} == GEMMA_DEPTH


def test_preflight_stops_a_random_pi05(tiny_dir, tmp_path):
    """The preflight with a tiny random Pi0.5 (real LeRobot code, untrained weights) fails naming the checkpoint,
    and writes no result that the policy jobs could start from."""
    from vlaprobe.preflight import PreflightError, PreflightJob, run_preflight

    job = PreflightJob(
        suite="libero_goal",
        task="put_the_bowl_on_the_stove",
        episodes=2,
        min_success=0.5,
        policy="pi05",
        policy_options={"model": str(tiny_dir)},
        height=64,
        width=64,
        max_steps=10,
        settle_steps=2,
    )
    out = tmp_path / "policy.json"
    with pytest.raises(PreflightError, match=rf"pi05 \({tiny_dir}\) succeeded in 0/2 greedy episodes"):
        run_preflight(job, out)
    assert not out.exists()


def _lerobot_inputs(formatted: dict) -> dict:
    """LeRobot 0.6.1's policy inputs from its LIBERO env's formatted observation: its observation
    preprocessing, then LiberoProcessorStep (cameras flipped, eef quaternion to axis-angle, 8-d state)."""
    import torch
    from lerobot.envs.utils import preprocess_observation
    from lerobot.processor.env_processor import LiberoProcessorStep

    batch = preprocess_observation(formatted)
    flat = {k: v for k, v in batch.items() if k != "observation.robot_state"}
    flat["observation.robot_state"] = {
        g: {k: torch.as_tensor(v).unsqueeze(0) for k, v in part.items()}
        for g, part in formatted["robot_state"].items()
        if g in ("eef", "gripper")
    }
    return LiberoProcessorStep()._process_observation(flat)


def _lerobot_env(**kw):
    from lerobot.envs.libero import LiberoEnv as LeRobotLiberoEnv
    from lerobot.envs.libero import _get_suite

    from vlaprobe.sim import list_tasks

    return LeRobotLiberoEnv(
        _get_suite("libero_goal"),
        list_tasks("libero_goal").index(TASK),
        "libero_goal",
        obs_type="pixels_agent_pos",
        observation_width=64,
        observation_height=64,
        **kw,
    )


def _assert_same_inputs(vla, ours: dict, theirs: dict) -> None:
    import torch

    for key in vla.image_keys:
        assert torch.equal(ours[key], theirs[key]), key
    np.testing.assert_allclose(
        ours["observation.state"].numpy(), theirs["observation.state"].numpy(), atol=1e-6
    )


def test_pi05_inputs_equal_lerobot_libero_processing(tiny, env_factory):
    """Our Pi0.5/SmolVLA inputs from one LIBERO observation equal what LeRobot 0.6.1's own LIBERO env, its
    observation preprocessing and LiberoProcessorStep make of robosuite's raw observation at the same simulator
    state (set in LeRobot's env from ours, which recomputes it: fresh timing on both sides): images
    bit-identical, the 8-d state within 1e-6."""
    kind, directory = tiny
    vla = load_vla(VLAConfig(kind=kind, model=str(directory), cameras=tuple(CAMS)))
    env = env_factory(TASK, cameras=tuple(CAMS))
    obs = env.reset(2, 11)
    for _ in range(4):
        obs, *_ = env.step(np.array([0.4, -0.2, 0.1, 0.0, 0.0, 0.1, -1.0]), render=False)
    obs["images"] = env.render()
    ours = vla.raw_batch([obs["images"]], np.asarray([obs["state"]]), ["x"])
    theirs_env = _lerobot_env(init_states=False)  # the state is set from ours
    try:
        theirs_env._ensure_env()
        theirs_env._env.seed(11)  # the reset's seed places the fixtures (baked into the model, not in qpos)
        theirs_env._env.reset()
        d = env.sim.data
        raw = theirs_env._env.set_init_state(np.concatenate([[d.time], d.qpos, d.qvel]))
        theirs = _lerobot_inputs(theirs_env._format_raw_obs(raw))
    finally:
        theirs_env.close()
    _assert_same_inputs(vla, ours, theirs)


def test_stale_timing_sees_what_lerobots_own_episode_sees(env_factory, tmp_path):
    """``sim.observation_timing: stale``: an episode of ours and one of LeRobot's own LIBERO env (its reset from
    the same official state and seed, its 10 settle steps, the same actions) give the policy the same inputs at
    every step, read where robosuite's observables sample them: images bit-identical, state within 1e-6."""
    directory = BUILDERS["pi05"](tmp_path / "stale_pi05", cameras=2)
    vla = load_vla(VLAConfig(kind="pi05", model=str(directory), cameras=tuple(CAMS)))
    env = env_factory(TASK, cameras=tuple(CAMS))
    rng = np.random.default_rng(4)
    actions = np.concatenate([rng.uniform(-0.6, 0.6, (6, 6)), np.full((6, 1), -1.0)], axis=1)
    env.observation_timing = "stale"
    from vlaprobe.sim import init_states

    # LeRobot's own reset, from the official state 2: its loader expects torch pickles where this LIBERO ships
    # .npz files, so the states it would load are handed to it (as LIBERO's benchmark API reads them).
    theirs_env = _lerobot_env(init_states=False)
    theirs_env.init_states, theirs_env._init_states, theirs_env.init_state_id = (
        True,
        init_states("libero_goal", TASK),
        2,
    )
    try:
        obs = env.reset(2, 11)
        formatted, _ = theirs_env.reset(seed=11)
        seen = [(obs, formatted)]
        for a in actions:
            obs, *_ = env.step(a)
            formatted, *_ = theirs_env.step(a)
            seen.append((obs, formatted))
    finally:
        env.observation_timing = "fresh"
        theirs_env.close()
    for obs, formatted in seen:
        ours = vla.raw_batch([obs["images"]], np.asarray([obs["state"]]), ["x"])
        _assert_same_inputs(vla, ours, _lerobot_inputs(formatted))
