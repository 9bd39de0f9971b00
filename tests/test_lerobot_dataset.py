"""Rollout shards through LeRobot's own dataset API and back: a real LIBERO shard exported with
`export_lerobot` loads with `LeRobotDataset` frame for frame, imports back to the same non-image columns, and a
dataset recorded elsewhere (made here with LeRobot's writer) enters the feature stage without re-simulating.

Runs in the `vla` environment (LeRobot 0.6.1 with its `dataset` extra); skipped elsewhere unless
VLAPROBE_REQUIRE_VLA=1 (CI's second environment), where a missing LeRobot fails.
"""

from __future__ import annotations

import os

import numpy as np
import pyarrow.parquet as pq
import pytest

if os.environ.get("VLAPROBE_REQUIRE_VLA") != "1":
    pytest.importorskip("lerobot.datasets.lerobot_dataset", reason="the `vla` extra (LeRobot 0.6.1) is not installed")

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from vlaprobe import targets  # noqa: E402
from vlaprobe.contracts import check_rollout_table  # noqa: E402
from vlaprobe.frames import decode_images  # noqa: E402
from vlaprobe.lerobot_dataset import LeRobotFormatError, export_lerobot, import_lerobot  # noqa: E402

TASK = "put_the_cream_cheese_in_the_bowl"  # under the tiny config: one episode succeeds (91 steps), one fails
LAYOUT = "{suite}/{task}/block{block}.parquet"
# AV1 (LeRobot's default encoder, CRF 30) is lossy: the mean absolute pixel error of a decoded frame against
# its PNG, measured 2.4/255 on 128 px LIBERO frames; the bound leaves room for 64 px frames and codec builds.
MEAN_ABS_PIXEL_ERROR = 6.0


@pytest.fixture(scope="module")
def mixed_shard(tiny_config, tmp_path_factory):
    """A real rollout shard with one successful and one failed episode (so value_mc is not all zero)."""
    from vlaprobe.config import load_config, rollout_params
    from vlaprobe.rollouts import RolloutJob, run_rollout_shard

    out = tmp_path_factory.mktemp("mixed") / "block0.parquet"
    run_rollout_shard(RolloutJob(**rollout_params(load_config(tiny_config), "libero_goal", TASK, 0)), str(out))
    return out


def _images(path_or_table, column="image"):
    table = pq.read_table(path_or_table) if not hasattr(path_or_table, "column") else path_or_table
    return np.stack(decode_images(table, column)).astype(np.int16)


def test_exported_rollouts_load_in_lerobot_and_import_back_exactly(mixed_shard, rollout, tmp_path):
    shards = [mixed_shard, rollout]
    tables = [pq.read_table(p) for p in shards]
    assert {bool(s) for s in tables[0].column("success").to_pylist()} == {True, False}
    summary = export_lerobot(shards, tmp_path / "ds", repo_id="test/rollouts")
    frames = sum(t.num_rows for t in tables)
    assert summary["episodes"] == 4 and summary["frames"] == frames
    with pytest.raises(LeRobotFormatError, match="exists"):
        export_lerobot(shards, tmp_path / "ds")

    # LeRobot's own reader: every frame is ours, images within the codec's tolerance; the stored values are
    # exact (LeRobot's torch view casts float64 features to float32, so those compare at float32 there).
    ds = LeRobotDataset("test/rollouts", root=tmp_path / "ds", video_backend="pyav")
    assert len(ds) == frames and ds.num_episodes == 4 and ds.fps == 20
    stored = ds.hf_dataset.with_format(None)
    ours = [(t, r) for t in tables for r in range(t.num_rows)]  # episodes in shard order, each in t order
    picks = [0, 45, 90, 91, 150, frames - 1]
    decoded = []
    for i in picks:
        item, raw, (table, r) = ds[i], stored[i], ours[i]
        row = {c: table.column(c)[r].as_py() for c in table.column_names if not c.startswith("image")}
        assert item["frame_index"].item() == raw["frame_index"] == row["t"]
        assert item["task"] == row["instruction"] and raw["vlaprobe.episode_id"] == row["episode_id"]
        for ours_col, feature in (("action", "action"), ("proprio", "observation.state"),
                                  ("object_state", "observation.environment_state"),
                                  ("sim_state", "vlaprobe.sim_state")):
            assert raw[feature] == row[ours_col], ours_col
            np.testing.assert_array_equal(item[feature].numpy(), np.asarray(row[ours_col], np.float32))
        assert raw["success"] == row["success"] and raw["value_mc"] == row["value_mc"]
        assert raw["vlaprobe.episode_seed"] == row["episode_seed"] and raw["vlaprobe.render_s"] == row["render_s"]
        decoded.append((item["observation.images.agentview"].numpy().transpose(1, 2, 0) * 255).round())
    want = np.concatenate([_images(t) for t in tables])[picks]
    assert np.abs(np.stack(decoded) - want).mean() < MEAN_ABS_PIXEL_ERROR

    # And back: shard for shard, every non-image column and the shard metadata exactly.
    written = import_lerobot(tmp_path / "ds", str(tmp_path / "back" / LAYOUT), repo_id="test/rollouts")
    assert len(written) == 2
    for table, path in zip(tables, sorted(written, key=lambda p: TASK not in str(p))):
        back = check_rollout_table(path)
        assert back.column_names == table.column_names
        for c in table.column_names:
            if not c.startswith("image"):
                assert back.column(c).equals(table.column(c)), c
        meta = dict(back.schema.metadata)
        assert meta.pop(b"vlaprobe.imported_from") == str(tmp_path / "ds").encode()
        assert meta == table.schema.metadata
        assert np.abs(_images(back) - _images(table)).mean() < MEAN_ABS_PIXEL_ERROR
    with pytest.raises(LeRobotFormatError, match="would be replaced"):
        import_lerobot(tmp_path / "ds", str(tmp_path / "back" / LAYOUT), repo_id="test/rollouts")


def test_a_dataset_recorded_elsewhere_enters_the_feature_stage(mixed_shard, tmp_path):
    """LeRobot's writer with LIBERO-style keys (8-d state, `next.success` true at the last step), no vlaprobe
    columns: the import labels its episodes from the outcome and the instruction, and features read it."""
    src = pq.read_table(mixed_shard)
    images = decode_images(src)
    root = tmp_path / "elsewhere"
    feats = {"observation.images.agentview": {"dtype": "video", "shape": images[0].shape,
                                              "names": ["height", "width", "channels"]},
             "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
             "action": {"dtype": "float32", "shape": (7,), "names": None},
             "next.success": {"dtype": "bool", "shape": (1,), "names": None}}
    ds = LeRobotDataset.create("lab/libero_runs", fps=20, features=feats, root=root, use_videos=True,
                               video_backend="pyav")
    ids = src.column("episode_id").to_pylist()
    outcomes = []
    for eid in dict.fromkeys(ids):
        rows = [r for r, e in enumerate(ids) if e == eid]
        success = src.column("success")[rows[0]].as_py()
        outcomes.append(success)
        for k, r in enumerate(rows):
            ds.add_frame({"task": src.column("instruction")[r].as_py(), "observation.images.agentview": images[r],
                          "observation.state": np.asarray(src.column("proprio")[r].as_py()[:8], np.float32),
                          "action": np.asarray(src.column("action")[r].as_py(), np.float32),
                          "next.success": np.asarray([success and k == len(rows) - 1])})
        ds.save_episode()
    ds.finalize()

    layout = str(tmp_path / "results" / LAYOUT)
    with pytest.raises(LeRobotFormatError, match="name its LIBERO suite"):
        import_lerobot(root, layout, repo_id="lab/libero_runs", success_key="next.success")
    with pytest.raises(LeRobotFormatError, match="no outcome feature 'success'"):
        import_lerobot(root, layout, repo_id="lab/libero_runs", suite="libero_goal")
    with pytest.raises(LeRobotFormatError, match="is no instruction of suite 'libero_10'"):
        import_lerobot(root, layout, repo_id="lab/libero_runs", suite="libero_10", success_key="next.success")
    [path] = import_lerobot(root, layout, repo_id="lab/libero_runs", suite="libero_goal",
                            success_key="next.success", gamma=0.9)
    assert path == tmp_path / "results" / "libero_goal" / TASK / "block0.parquet"
    got = check_rollout_table(path)
    assert got.schema.metadata[b"vlaprobe.gamma"] == b"0.9"
    lengths = [ids.count(e) for e in dict.fromkeys(ids)]
    assert got.column("policy").unique().to_pylist() == ["lerobot:lab/libero_runs"]
    assert got.column("T").to_pylist() == [T for T in lengths for _ in range(T)]
    np.testing.assert_array_equal(got.column("value_mc").to_numpy(),
                                  np.concatenate([targets.value_mc(T, s, 0.9) for T, s in zip(lengths, outcomes)]))
    assert got.column("success").to_pylist() == src.column("success").to_pylist()
    assert got.column("action").equals(src.column("action"))
    assert got.column("proprio").to_pylist() == [p[:8] for p in pq.read_table(mixed_shard).column("proprio")
                                                 .to_pylist()]
    assert set(got.column("init_index").to_pylist()) == {-1}

    # The offline stages read it in place: an EfficientNet feature shard of the imported frames.
    from vlaprobe.features import run_feature_shard

    entry = {"name": "efficientnet_lite0", "kind": "efficientnet_lite0", "layers": ["head"]}
    out = tmp_path / "head.parquet"
    run_feature_shard(entry, str(path), {"head": str(out)}, batch_size=64, threads=1)
    feat = pq.read_table(out)
    assert feat.num_rows == got.num_rows and feat.column("t").equals(got.column("t"))
