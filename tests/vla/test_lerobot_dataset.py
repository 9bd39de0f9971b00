"""Rollout shards through LeRobot's own dataset API and back: real LIBERO shards (two cameras, two seed blocks)
exported with `export_lerobot` load with `LeRobotDataset` row for row, import back to the same non-image columns
and metadata, and a dataset recorded elsewhere (made here with LeRobot's writer) enters the feature stage
without re-simulating.

Runs in the `vla` environment (LeRobot 0.6.1 with its `dataset` extra); skipped elsewhere unless
VLAPROBE_REQUIRE_VLA=1 (CI's second environment), where a missing LeRobot fails.
"""

from __future__ import annotations

import os

import numpy as np
import pyarrow.parquet as pq
import pytest

if os.environ.get("VLAPROBE_REQUIRE_VLA") != "1":
    pytest.importorskip(
        "lerobot.datasets.lerobot_dataset", reason="the `vla` extra (LeRobot 0.6.1) is not installed"
    )

from lerobot.datasets.lerobot_dataset import LeRobotDataset  # noqa: E402

from vlaprobe import targets  # noqa: E402
from vlaprobe.cli import main  # noqa: E402
from vlaprobe.lerobot_dataset import (
    SCALARS,
    STRINGS,
    VECTORS,
    LeRobotFormatError,
    export_lerobot,  # noqa: E402
    import_lerobot,
)
from vlaprobe.storage.contracts import check_rollout_table
from vlaprobe.storage.frames import decode_images

pytestmark = pytest.mark.vla  # the module's tier: needs the vla extra (LeRobot, Python 3.12)

TASK = "put_the_cream_cheese_in_the_bowl"  # under the tiny config: one episode succeeds (91 steps), one fails
CAMS = ["agentview", "robot0_eye_in_hand"]
LAYOUT = "{suite}/{task}/block{block}.parquet"
# AV1 (LeRobot's default encoder, CRF 30) is lossy: the mean absolute pixel error of a decoded frame against
# its PNG was 2.4/255 on 128 px LIBERO frames; the per-frame bound leaves room for 64 px frames and codec builds.
MEAN_ABS_PIXEL_ERROR = 8.0


@pytest.fixture(scope="module")
def shards(tiny_config, tmp_path_factory):
    """Two real rollout shards of one task with both cameras: block 0 (one success, one failure, so value_mc
    is not all zero) and block 1 cut to 12 steps."""
    from vlaprobe.config import load_config, rollout_params
    from vlaprobe.rollouts import RolloutJob, run_rollout_shard

    cfg = load_config(tiny_config)
    cfg["rollouts"]["blocks"] = 2
    out = tmp_path_factory.mktemp("shards")
    paths = []
    for block, steps in ((0, 95), (1, 12)):
        job = RolloutJob(
            **{**rollout_params(cfg, "libero_goal", TASK, block), "cameras": CAMS, "max_steps": steps}
        )
        paths.append(out / f"block{block}.parquet")
        run_rollout_shard(job, str(paths[-1]))
    return paths


def _images(table, column):
    return np.stack(decode_images(table, column)).astype(np.int16)


def _frame_errors(got: np.ndarray, want: np.ndarray) -> None:
    """Each decoded frame is its own PNG's within the codec's tolerance, and nearer to it than to the frames
    before and after (so no frame is shifted or swapped), wherever those differ from it."""
    err = np.abs(got - want).mean(axis=(1, 2, 3))
    assert err.max() < MEAN_ABS_PIXEL_ERROR, err.max()
    for d in (-1, 1):
        other = np.abs(got - np.roll(want, d, axis=0)).mean(axis=(1, 2, 3))
        apart = np.abs(want - np.roll(want, d, axis=0)).mean(axis=(1, 2, 3)) > 2 * MEAN_ABS_PIXEL_ERROR
        assert np.all(err[apart] < other[apart])


def test_exported_rollouts_load_in_lerobot_and_import_back_exactly(shards, tmp_path):
    tables = [pq.read_table(p) for p in shards]
    assert {bool(s) for s in tables[0].column("success").to_pylist()} == {True, False}
    root = tmp_path / "ds"
    assert main(["export-lerobot", *map(str, shards), "--out", str(root), "--repo-id", "test/rollouts"]) == 0
    frames = sum(t.num_rows for t in tables)

    # LeRobot's own reader, every row: the stored values are ours exactly (LeRobot's torch view casts float64
    # features to float32, so those compare at float32 there), the videos decode to our frames.
    ds = LeRobotDataset("test/rollouts", root=root, video_backend="pyav")
    assert len(ds) == frames and ds.num_episodes == 4 and ds.fps == 20
    stored = ds.hf_dataset.with_format(None).to_dict()
    ours = {
        c: [v for t in tables for v in t.column(c).to_pylist()]
        for c in tables[0].column_names
        if not c.startswith("image")
    }
    assert stored["frame_index"] == ours["t"]
    order = {e: i for i, e in enumerate(dict.fromkeys(ours["episode_id"]))}  # one LeRobot episode per ours
    assert stored["episode_index"] == [order[e] for e in ours["episode_id"]]
    assert [ds.meta.tasks.iloc[i].name for i in stored["task_index"]] == ours["instruction"]
    for col, (name, _) in {**VECTORS, **SCALARS}.items():
        assert stored[name] == ours[col], col
    for col, name in STRINGS.items():
        assert stored[name] == ours[col], col
    for i in (0, frames - 1):
        np.testing.assert_array_equal(ds[i]["vlaprobe.sim_state"].numpy(), np.float32(ours["sim_state"][i]))
    for r in (0, 45, 90, 150):
        for cam, col in zip(CAMS, ("image", f"image_{CAMS[1]}")):
            got = (ds[r][f"observation.images.{cam}"].numpy().transpose(1, 2, 0) * 255).round()
            want = _images(tables[0], col)[r]
            assert np.abs(got - want).mean() < MEAN_ABS_PIXEL_ERROR

    # And back: shard for shard, every non-image column and the shard metadata exactly.
    back_dir = tmp_path / "back"
    assert main(["import-lerobot", str(root), "--results", str(back_dir)]) == 0
    for block, table in enumerate(tables):
        back = check_rollout_table(
            back_dir / "rollouts" / LAYOUT.format(suite="libero_goal", task=TASK, block=block)
        )
        assert back.column_names == table.column_names
        for c in table.column_names:
            if not c.startswith("image"):
                assert back.column(c).equals(table.column(c)), c
        meta = dict(back.schema.metadata)
        assert meta.pop(b"vlaprobe.imported_from") == str(root).encode()
        assert meta == table.schema.metadata
        for col in ("image", f"image_{CAMS[1]}"):
            _frame_errors(_images(back, col), _images(table, col))

    # Refusals: existing outputs (the CLI, then the library), a shard given twice, a gamma of its own.
    assert main(["import-lerobot", str(root), "--results", str(back_dir)]) == 2
    assert main(["export-lerobot", str(shards[1]), "--out", str(root)]) == 2
    with pytest.raises(LeRobotFormatError, match="is no LeRobot dataset"):
        export_lerobot(shards, tmp_path / "back", overwrite=True)
    with pytest.raises(LeRobotFormatError, match="both libero_goal/.*/1"):
        export_lerobot([shards[1], shards[1]], tmp_path / "twice")
    assert not (tmp_path / "twice").exists()
    with pytest.raises(LeRobotFormatError, match="give neither"):
        import_lerobot(root, str(tmp_path / "g" / LAYOUT), gamma=0.9)
    # --force replaces a dataset, with the new shards only.
    assert main(["export-lerobot", str(shards[1]), "--out", str(root), "--force"]) == 0
    assert LeRobotDataset("test/rollouts", root=root, video_backend="pyav").num_episodes == 2


def test_a_dataset_recorded_elsewhere_enters_the_feature_stage(shards, tmp_path):
    """LeRobot's writer with LIBERO-style keys (8-d state, `next.success` true at the last step), no vlaprobe
    columns: the import labels its episodes from the outcome and the instruction, and features read it."""
    src = pq.read_table(shards[0])
    images = decode_images(src)
    root = tmp_path / "elsewhere"
    feats = {
        "observation.images.agentview": {
            "dtype": "video",
            "shape": images[0].shape,
            "names": ["height", "width", "channels"],
        },
        "observation.state": {"dtype": "float32", "shape": (8,), "names": None},
        "action": {"dtype": "float32", "shape": (7,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
    }
    ds = LeRobotDataset.create(
        "lab/libero_runs", fps=20, features=feats, root=root, use_videos=True, video_backend="pyav"
    )
    ids = src.column("episode_id").to_pylist()
    outcomes = []
    for eid in dict.fromkeys(ids):
        rows = [r for r, e in enumerate(ids) if e == eid]
        success = src.column("success")[rows[0]].as_py()
        outcomes.append(success)
        for k, r in enumerate(rows):
            ds.add_frame(
                {
                    "task": src.column("instruction")[r].as_py(),
                    "observation.images.agentview": images[r],
                    "observation.state": np.asarray(src.column("proprio")[r].as_py()[:8], np.float32),
                    "action": np.asarray(src.column("action")[r].as_py(), np.float32),
                    "next.success": np.asarray([success and k == len(rows) - 1]),
                }
            )
        ds.save_episode()
    ds.finalize()

    layout = str(tmp_path / "results" / LAYOUT)
    with pytest.raises(LeRobotFormatError, match="name its LIBERO suite"):
        import_lerobot(root, layout, success_key="next.success")
    with pytest.raises(LeRobotFormatError, match="no feature 'success'"):
        import_lerobot(root, layout, suite="libero_goal")
    with pytest.raises(LeRobotFormatError, match="is no instruction of suite 'libero_10'"):
        import_lerobot(root, layout, suite="libero_10", success_key="next.success")
    [path] = import_lerobot(root, layout, suite="libero_goal", success_key="next.success", gamma=0.9)
    assert path == tmp_path / "results" / "libero_goal" / TASK / "block0.parquet"
    got = check_rollout_table(path)
    assert got.schema.metadata[b"vlaprobe.gamma"] == b"0.9"
    lengths = [ids.count(e) for e in dict.fromkeys(ids)]
    assert got.column("policy").unique().to_pylist() == ["lerobot:elsewhere"]
    assert got.column("T").to_pylist() == [T for T in lengths for _ in range(T)]
    np.testing.assert_array_equal(
        got.column("value_mc").to_numpy(),
        np.concatenate([targets.value_mc(T, s, 0.9) for T, s in zip(lengths, outcomes)]),
    )
    assert got.column("success").to_pylist() == src.column("success").to_pylist()
    assert got.column("action").equals(src.column("action"))
    assert got.column("proprio").to_pylist() == [p[:8] for p in src.column("proprio").to_pylist()]
    assert set(got.column("init_index").to_pylist()) == {-1}
    _frame_errors(_images(got, "image"), _images(src, "image"))

    # The offline stages read it in place: an EfficientNet feature shard of the imported frames.
    from vlaprobe.features import run_feature_shard

    entry = {"name": "efficientnet_lite0", "kind": "efficientnet_lite0", "layers": ["head"]}
    out = tmp_path / "head.parquet"
    run_feature_shard(entry, str(path), {"head": str(out)}, batch_size=64, threads=1)
    feat = pq.read_table(out)
    assert feat.num_rows == got.num_rows and feat.column("t").equals(got.column("t"))
