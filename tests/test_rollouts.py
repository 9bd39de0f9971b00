"""Rollout shards: the frame-table contract, reproducibility, and resuming after a killed job."""

from __future__ import annotations

import json

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vlaprobe import rollouts
from vlaprobe.config import load_config, rollout_params
from vlaprobe.rollouts import RolloutJob, run_rollout_shard
from vlaprobe.storage.contracts import ROLLOUT_COLUMNS, TIMING_COLUMNS, ContractError, check_rollout_table
from vlaprobe.storage.frames import decode_png

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator


@pytest.fixture(scope="module")
def job(tiny_config) -> RolloutJob:
    settings = rollout_params(load_config(tiny_config), "libero_goal", "put_the_bowl_on_the_stove", 0)
    return RolloutJob(**{**settings, "max_steps": 12})  # short episodes: these tests are about the shard


def without_timing(path) -> pl.DataFrame:
    return pl.read_parquet(path).drop(list(TIMING_COLUMNS))


@pytest.fixture(scope="module")
def shard(job, tmp_path_factory):
    out = tmp_path_factory.mktemp("shard") / "block0.parquet"
    run_rollout_shard(job, str(out))
    return out


def test_shard_follows_the_contract(shard, job):
    table = check_rollout_table(shard)
    assert set(ROLLOUT_COLUMNS) <= set(table.column_names)
    df = pl.read_parquet(shard)
    assert df["episode_id"].n_unique() == job.episodes_per_block
    assert df["T"].max() <= job.max_steps
    img = decode_png(df["image"][0])
    assert img.shape == (job.height, job.width, 3)
    meta = pq.read_schema(shard).metadata
    assert float(meta[b"vlaprobe.gamma"]) == job.gamma
    assert len(df["object_state"][0]) == len(json.loads(meta[b"vlaprobe.object_state"]))
    assert (
        json.loads(meta[b"vlaprobe.job"])["render_quality"] == job.render_quality == "lowpoly"
    )  # the tiny config's
    assert not (shard.parent / (shard.name + ".journal")).exists()


def test_a_successful_episode_carries_its_discounted_return(job, tmp_path):
    """At temperature 0 the stove expert succeeds in ~80 steps: every frame's ``value_mc`` is gamma^(T-1-t)
    (numpy here), ``success`` and ``T`` are the episode's, and the shard passes its contract check."""
    import numpy as np

    win = RolloutJob(
        **{
            **job.__dict__,
            "task": "turn_on_the_stove",
            "episodes_per_block": 1,
            "max_steps": 150,
            "height": 64,
            "width": 64,
            "policy_options": {"temperature": 0.0},
        }
    )
    out = tmp_path / "win.parquet"
    run_rollout_shard(win, str(out))
    check_rollout_table(out)
    df = pl.read_parquet(out)
    T = df.height
    assert df["success"].all() and (df["T"] == T).all() and T < 150
    assert df["t"].to_list() == list(range(T))
    assert np.allclose(df["value_mc"].to_numpy(), job.gamma ** (T - 1 - np.arange(T)))


def test_same_config_same_table(shard, job, tmp_path):
    again = tmp_path / "again.parquet"
    run_rollout_shard(job, str(again))
    assert without_timing(again).equals(without_timing(shard))


def test_killed_job_resumes_without_loss_or_duplicates(shard, job, tmp_path, monkeypatch):
    out = tmp_path / "resumed.parquet"
    real = rollouts.run_episode
    calls = {"n": 0}

    def dies_on_second_episode(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2:
            raise KeyboardInterrupt("killed")
        return real(*args, **kwargs)

    monkeypatch.setattr(rollouts, "run_episode", dies_on_second_episode)
    with pytest.raises(KeyboardInterrupt):
        run_rollout_shard(job, str(out))
    assert not out.exists()
    assert len(list((tmp_path / "resumed.parquet.journal").glob("episode_*.parquet"))) == 1

    seen = []
    monkeypatch.setattr(
        rollouts, "run_episode", lambda *a, **k: seen.append(k["episode_index"]) or real(*a, **k)
    )
    run_rollout_shard(job, str(out))
    assert seen == [1]  # only the unfinished episode ran again
    assert without_timing(out).equals(without_timing(shard))


def test_journal_of_other_settings_is_refused_not_deleted(job, tmp_path):
    """Another configuration's finished episodes are neither resumed nor deleted: the run stops at once,
    saying how to clear them; a second writer of the same output is refused while the first holds it."""
    from vlaprobe.storage.journal import EpisodeJournal, JournalError

    out = tmp_path / "x.parquet"
    journal = tmp_path / "x.parquet.journal"
    journal.mkdir()
    (journal / "fingerprint.json").write_text('{"fingerprint": "someone-else"}')
    pq.write_table(pa.table({"a": [1]}), journal / "episode_000000.parquet")
    with pytest.raises(JournalError, match=f"rm -r {journal}"):
        run_rollout_shard(job, str(out))
    assert (journal / "episode_000000.parquet").exists() and not out.exists()
    first = EpisodeJournal(tmp_path / "y.parquet", "abc")
    with pytest.raises(JournalError, match="another run is writing"):
        EpisodeJournal(tmp_path / "y.parquet", "abc")
    first.finalize(pa.schema([("a", pa.int64())]))
    again = EpisodeJournal(tmp_path / "y.parquet", "abc")  # the lock went with the finished journal
    again.close()
    assert EpisodeJournal(tmp_path / "y.parquet", "other").done() == set()  # no episodes: nothing to refuse


def test_contract_check_catches_broken_tables(shard):
    table = pq.read_table(shard)
    with pytest.raises(ContractError, match="missing column 'value_mc'"):
        check_rollout_table(table.drop_columns(["value_mc"]))
    bad = table.set_column(
        table.schema.get_field_index("value_mc"), "value_mc", pa.array([0.5] * table.num_rows, pa.float64())
    )
    with pytest.raises(ContractError, match="value_mc"):  # neither 0 (failure) nor gamma**(T-1-t)
        check_rollout_table(bad)
    with pytest.raises(ContractError, match="type"):
        check_rollout_table(
            table.set_column(table.schema.get_field_index("t"), "t", table.column("t").cast(pa.int64()))
        )


def test_preflight_refuses_a_policy_that_never_succeeds(tmp_path):
    """A policy that cannot succeed (5 steps to turn the stove on) fails the preflight naming itself, the
    success seen, the floor and the known causes, and leaves no result file."""
    from vlaprobe.preflight import PreflightError, PreflightJob, run_preflight

    job = PreflightJob(
        suite="libero_goal",
        task="turn_on_the_stove",
        episodes=2,
        min_success=0.5,
        max_steps=5,
        height=64,
        width=64,
        settle_steps=2,
    )
    out = tmp_path / "preflight.json"
    with pytest.raises(
        PreflightError,
        match=r"scripted_expert succeeded in 0/2 greedy episodes of turn_on_the_stove "
        r"\(0%\), below the floor of 50%.*pi05_libero_base",
    ):
        run_preflight(job, out)
    assert not out.exists()
