"""Artifacts say what they are, and every reader checks it: a file copied to another artifact's path, a
shard of other settings, a probe of another backbone are refused naming the file and the field; a shard that
another tool rewrote with equivalent Arrow types is accepted; a job that fails before its first episode leaves
no journal behind."""

from __future__ import annotations

import json
import shutil

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vlaprobe.cli import main
from vlaprobe.features import run_feature_shard
from vlaprobe.probes import (
    ProbeInputError,
    RidgeProbe,
    load_probe,
    load_probe_data,
    probe_identity,
    save_probe,
)
from vlaprobe.storage import parquet
from vlaprobe.storage.contracts import ContractError, check_rollout_table, rollout_identity
from vlaprobe.storage.identity import IdentityError, identity_of

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

DRAWER = "open_the_middle_drawer_of_the_cabinet"  # the task of the shared ``rollout`` shard (block 0)
RP = {"name": "random_projection", "kind": "random_projection", "dim": 8, "seed": 0}


def dag_path(root, task=DRAWER, block=0):
    path = root / "results" / "rollouts" / "libero_goal" / task / f"block{block}.parquet"
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def features_of(rollout, out, entry=RP):
    run_feature_shard(entry, str(rollout), {"features": str(out)})
    return out


def one_error(capsys, argv) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vlaprobe: error: "), err
    return err[0]


def test_a_rollout_shard_records_what_it_is(rollout):
    ident = identity_of(pq.read_schema(rollout).metadata)
    assert {k: ident[k] for k in ("artifact", "suite", "task", "block")} == {
        "artifact": "rollout_shard",
        "suite": "libero_goal",
        "task": DRAWER,
        "block": 0,
    }
    ids = pq.read_table(rollout, columns=["episode_id"]).column("episode_id").unique().to_pylist()
    assert ident["episode_ids"] == ids and ident["gamma"] == 0.99 and len(ident["config_sha"]) == 16


def test_a_shard_copied_to_another_tasks_path_is_refused(rollout, tmp_path, capsys):
    """The path names the artifact: a drawer shard at the stove's path fails check-rollouts and the feature
    stage, naming the file and the field, before any work."""
    fake = dag_path(tmp_path, "turn_on_the_stove")
    shutil.copy(rollout, fake)
    with pytest.raises(
        IdentityError,
        match=rf"{fake}: its task is '{DRAWER}', but 'turn_on_the_stove' is what "
        rf"its path names",
    ):
        check_rollout_table(fake)
    assert "its task is" in one_error(capsys, ["check-rollouts", str(fake)])
    out = tmp_path / "feat.parquet"
    with pytest.raises(IdentityError, match="its task is"):
        features_of(fake, out)
    assert not out.exists()
    block = dag_path(tmp_path, DRAWER, 1)  # another block of the same task
    shutil.copy(rollout, block)
    with pytest.raises(IdentityError, match="its block is 0, but 1 is what its path names"):
        check_rollout_table(block)


def test_episode_ids_are_unique_across_the_shards_a_job_reads(rollout, tmp_path, capsys):
    twin = tmp_path / "twin.parquet"
    shutil.copy(rollout, twin)
    msg = one_error(capsys, ["check-rollouts", str(rollout), str(twin)])
    assert str(twin) in msg and "is also in" in msg and str(rollout) in msg


def test_a_shard_rewritten_by_polars_is_read_as_the_same_frames(rollout, tmp_path, capsys):
    """polars writes large_string, large_binary and large_list and drops the file metadata: the same frames,
    accepted by check-rollouts and the feature stage, which computes the same features."""
    rewritten = tmp_path / "polars.parquet"
    pl.read_parquet(rollout).write_parquet(rewritten)
    types = pq.read_schema(rewritten)
    assert types.field("episode_id").type == pa.large_string() and types.metadata is None
    assert main(["check-rollouts", str(rewritten)]) == 0 and "OK" in capsys.readouterr().out
    assert check_rollout_table(rewritten).equals(check_rollout_table(rollout).replace_schema_metadata(None))
    a = pq.read_table(features_of(rollout, tmp_path / "a.parquet"))
    b = pq.read_table(features_of(rewritten, tmp_path / "b.parquet"))
    assert a.column("feature").equals(b.column("feature"))


def _with_value(rollout, out, column: str, value: float):
    """``rollout`` rewritten to ``out`` with row 5's ``column`` (its first entry, for a list) set to ``value``."""
    table = pq.read_table(rollout)
    values = table.column(column).to_pylist()
    cell = values[5]
    values[5] = [value, *cell[1:]] if isinstance(cell, list) else value
    pq.write_table(
        table.set_column(
            table.schema.get_field_index(column), column, pa.array(values, table.schema.field(column).type)
        ),
        out,
    )
    return out


@pytest.mark.parametrize(
    "column, value",
    [("proprio", "nan"), ("action", "nan"), ("object_state", "nan"), ("sim_state", "nan"), ("reward", "inf")],
)
def test_a_nan_in_frame_values_is_refused_naming_file_column_and_row(rollout, tmp_path, column, value):
    bad = _with_value(rollout, tmp_path / "bad.parquet", column, float(value))
    with pytest.raises(ContractError, match=rf"{bad}: column '{column}', row 5: {value}"):
        check_rollout_table(bad)


def test_an_unrecorded_reward_may_be_nan(rollout, tmp_path):
    """A dataset recorded elsewhere without rewards (LeRobot's next.reward absent) stores NaN there: no stage
    reads the reward (the value target comes from success), so the shard is accepted."""
    check_rollout_table(_with_value(rollout, tmp_path / "unrecorded.parquet", "reward", float("nan")))


def test_a_shard_of_another_gamma_is_refused_by_the_probe(rollout, tmp_path):
    feats = features_of(rollout, tmp_path / "f.parquet")
    X, _ = load_probe_data([str(feats)], [str(rollout)], gamma=0.99)
    assert X.shape[1] == 8
    with pytest.raises(
        IdentityError, match=rf"{rollout}: written at gamma 0.99 .* but gamma 0.9 was asked for"
    ):
        load_probe_data([str(feats)], [str(rollout)], gamma=0.9)


def test_features_of_another_rollout_shard_or_backbone_are_refused(rollout, tmp_path):
    """A feature shard read beside a rollout shard it was not computed from (the rollouts rerun under other
    settings at the same path), or of another backbone than the probe asks for, is refused."""
    feats = features_of(rollout, tmp_path / "f.parquet")
    table = pq.read_table(rollout)
    ident = identity_of(table.schema.metadata)
    rerun = tmp_path / "rerun.parquet"
    meta = {
        **{k.decode(): v.decode() for k, v in table.schema.metadata.items()},
        "vlaprobe.identity": json.dumps({**ident, "config_sha": "0" * 16}),
    }
    pq.write_table(table.replace_schema_metadata(meta), rerun)
    with pytest.raises(
        IdentityError, match=rf"{feats}: its config_sha is .* in the rollout shard it is read beside"
    ):
        load_probe_data([str(feats)], [str(rerun)])
    with pytest.raises(
        IdentityError,
        match=rf"{feats}: its backbone is 'random_projection', but 'proprio' was "
        rf"asked for",
    ):
        load_probe_data([str(feats)], [str(rollout)], expect={"backbone": "proprio", "layer": "features"})


def _probe(tmp_path, width: int, identity: dict | None, name="probe.npz") -> str:
    rng = np.random.default_rng(0)
    X = rng.standard_normal((120, width))
    probe = RidgeProbe(cv=2).fit(X, X[:, 0] + 0.1 * rng.standard_normal(120), np.arange(120) % 4)
    path = tmp_path / name
    save_probe(probe, path, identity)
    return str(path)


def test_the_online_scorer_refuses_a_probe_of_another_backbone_whatever_its_width(tmp_path):
    from vlaprobe.online.scorer import ProbeScorer

    args = ("libero_goal", DRAWER, "open the middle drawer of the cabinet")
    other = _probe(
        tmp_path,
        15,
        {"artifact": "probe", "backbone": "random_projection", "layer": "features", "dim": 15},
        "other.npz",
    )  # the width of proprio's features
    with pytest.raises(
        IdentityError,
        match=rf"{other}: its backbone is 'random_projection', but 'proprio' was "
        rf"asked for",
    ):
        ProbeScorer({"name": "proprio", "kind": "proprio"}, "features", other, *args)
    mine = _probe(tmp_path, 15, {"artifact": "probe", "backbone": "proprio", "layer": "features", "dim": 15})
    scorer = ProbeScorer({"name": "proprio", "kind": "proprio"}, "features", mine, *args)
    assert scorer.identity["backbone"] == "proprio" and len(scorer.identity["sha"]) == 16


def test_a_probe_file_names_itself_when_it_is_no_probe_or_another_runs(tmp_path):
    junk = tmp_path / "probe.npz"
    junk.write_bytes(b"not a probe")
    with pytest.raises(ProbeInputError, match=rf"{junk}: not a probe file"):
        load_probe(str(junk))
    run = tmp_path / "probes" / "proprio" / "features" / "value_mc" / "demo" / "seed1"
    run.mkdir(parents=True)
    ident = {
        "artifact": "probe",
        "backbone": "proprio",
        "layer": "features",
        "target": "value_mc",
        "split": "demo",
        "seed": 0,
        "dim": 4,
    }
    copied = _probe(run, 4, ident)  # seed 0's probe at seed 1's path
    with pytest.raises(IdentityError, match="its seed is 0, but 1 is what its path names"):
        load_probe(copied)


def test_probe_metrics_at_another_runs_path_are_refused(tmp_path):
    from vlaprobe.reporting.tables import read_metrics

    run = tmp_path / "probes" / "proprio" / "features" / "value_mc" / "task" / "seed0"
    run.mkdir(parents=True)
    (run / "metrics.json").write_text(
        json.dumps(
            {
                "backbone": "proprio",
                "layer": "features",
                "target": "value_mc",
                "split": "demo",
                "seed": 0,
                "r2": 0.5,
            }
        )
    )
    with pytest.raises(IdentityError, match="its split is 'demo', but 'task' is what its path names"):
        read_metrics([str(run / "metrics.json")])


def test_a_probe_records_backbone_layer_width_gamma_and_its_shards(rollout, tmp_path):
    feats = features_of(rollout, tmp_path / "f.parquet")
    settings = {
        "target": "value_mc",
        "split": "demo",
        "seed": 3,
        "info": {"backbone": "random_projection", "layer": "features"},
    }
    ident = probe_identity([str(feats)], [str(rollout)], settings, 8, None)
    assert {k: ident[k] for k in ("backbone", "layer", "target", "split", "seed", "dim", "gamma")} == {
        "backbone": "random_projection",
        "layer": "features",
        "target": "value_mc",
        "split": "demo",
        "seed": 3,
        "dim": 8,
        "gamma": 0.99,
    }
    again = features_of(
        rollout, tmp_path / "g.parquet", {**RP, "seed": 1}
    )  # other features, other shards hash
    assert (
        probe_identity([str(again)], [str(rollout)], settings, 8, None)["shards_sha"] != ident["shards_sha"]
    )


def test_an_online_file_at_another_units_path_fails_the_merge(tmp_path):
    from vlaprobe.online import load_episodes
    from vlaprobe.online.merge import MergeError

    path = tmp_path / "online" / "fam" / "s1" / DRAWER / "value.parquet"
    path.parent.mkdir(parents=True)
    parquet.write_frame(
        pl.DataFrame(
            {
                "family": ["fam"],
                "server": ["s1"],
                "task": [DRAWER],
                "strategy": ["random"],
                "episode_index": [0],
            }
        ),
        path,
    )
    with pytest.raises(MergeError, match=rf"{path}: records of strategy random, but its path names 'value'"):
        load_episodes([str(path)])


def test_a_job_that_fails_before_its_first_episode_leaves_no_journal(tiny_config, tmp_path, monkeypatch):
    from vlaprobe.config import load_config, rollout_params
    from vlaprobe.rollouts import RolloutJob, run_rollout_shard

    job = RolloutJob(**rollout_params(load_config(tiny_config), "libero_goal", "turn_on_the_stove", 0))

    def no_env(*args, **kwargs):
        raise RuntimeError("no env here")

    monkeypatch.setattr(RolloutJob, "make_env", no_env)
    out = tmp_path / "block0.parquet"
    with pytest.raises(RuntimeError, match="no env here"):
        run_rollout_shard(job, str(out))
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_an_identity_derived_from_columns_must_agree_with_the_record(rollout, tmp_path):
    """The metadata's record and the rows must say the same (a table whose rows were swapped under it)."""
    table = pq.read_table(rollout)
    ident = identity_of(table.schema.metadata)
    assert rollout_identity(check_rollout_table(rollout))["task"] == DRAWER
    meta = {"vlaprobe.identity": json.dumps({**ident, "task": "turn_on_the_stove"})}
    bad = tmp_path / "bad.parquet"
    pq.write_table(table.replace_schema_metadata(meta), bad)
    with pytest.raises(
        IdentityError,
        match=rf"{bad}: its task is 'turn_on_the_stove', but '{DRAWER}' in its "
        rf"columns",
    ):
        check_rollout_table(bad)


def _rewritten(rollout, tmp_path, column, row, value, meta=None):
    table = pq.read_table(rollout)
    values = table.column(column).to_pylist()
    values[row] = value
    bad = tmp_path / f"{column}.parquet"
    changed = table.set_column(
        table.schema.get_field_index(column), column, pa.array(values, table.schema.field(column).type)
    )
    pq.write_table(changed.replace_schema_metadata(meta or table.schema.metadata), bad)
    return bad


def test_cells_that_break_a_frame_are_refused_naming_column_and_row(rollout, tmp_path):
    """A ragged vector, an episode whose instruction changes mid-way, an image that is no PNG, and two gammas
    in one file's metadata: check-rollouts refuses each before a stage trips on it."""
    table = pq.read_table(rollout)
    first = table.column("proprio")[0].as_py()
    ragged = _rewritten(rollout, tmp_path, "proprio", 3, first[:2])
    with pytest.raises(ContractError, match=rf"{ragged}: column 'proprio', row 3: 2 values where row 0 has"):
        check_rollout_table(ragged)
    told = _rewritten(rollout, tmp_path, "instruction", 4, "do a backflip")
    with pytest.raises(
        ContractError, match=r"column 'instruction' must be constant within an episode \(row 4"
    ):
        check_rollout_table(told)
    image = _rewritten(rollout, tmp_path, "image", 2, b"GIF89a not a png")
    with pytest.raises(ContractError, match=rf"{image}: column 'image', row 2: not a PNG image"):
        check_rollout_table(image)
    meta = {**table.schema.metadata, b"vlaprobe.gamma": b"0.9"}
    two = _rewritten(rollout, tmp_path, "t", 0, 0, meta)
    with pytest.raises(IdentityError, match=r"gamma 0.9 \(vlaprobe.gamma\) and 0.99 \(its identity record\)"):
        check_rollout_table(two)


def test_episodes_in_another_row_order_are_the_same_shard(rollout, tmp_path):
    table = pq.read_table(rollout)
    ids = table.column("episode_id").to_pylist()
    order = sorted(range(len(ids)), key=lambda i: (ids[i] != ids[-1], i))  # the last episode first
    moved = tmp_path / "moved.parquet"
    pq.write_table(table.take(order), moved)
    assert (
        rollout_identity(check_rollout_table(moved))["episode_ids"]
        == identity_of(table.schema.metadata)["episode_ids"]
    )


def test_image_cells_of_another_size_or_mode_are_refused_naming_the_row(rollout, tmp_path):
    import io

    from PIL import Image

    def png(size, mode="RGB") -> bytes:
        buf = io.BytesIO()
        Image.new(mode, size).save(buf, format="PNG")
        return buf.getvalue()

    first = pq.read_table(rollout).column("image")[0].as_py()
    width, height = Image.open(io.BytesIO(first)).size
    small = _rewritten(rollout, tmp_path, "image", 3, png((width // 2, height // 2)))
    with pytest.raises(
        ContractError,
        match=rf"row 3: a {width // 2}x{height // 2} PNG .* where frames are "
        rf"{width}x{height} 8-bit RGB",
    ):
        check_rollout_table(small)
    grey = _rewritten(rollout, tmp_path, "image", 4, png((width, height), "L"))
    with pytest.raises(ContractError, match="row 4: .* colour type 0"):
        check_rollout_table(grey)


def test_check_rollouts_names_a_directory_or_an_empty_shard(rollout, tmp_path, capsys):
    assert "is a directory, not a Parquet file" in one_error(capsys, ["check-rollouts", str(tmp_path)])
    empty = tmp_path / "empty.parquet"
    table = pq.read_table(rollout)
    pq.write_table(table.slice(0, 0), empty)
    assert "empty rollout shard (0 frames)" in one_error(capsys, ["check-rollouts", str(empty)])
