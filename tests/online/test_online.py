"""Online selection on the real LIBERO env: selection rules, determinism, kill/resume, and the merge."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import polars as pl
import pytest

from vlaprobe import seeds
from vlaprobe.online import MergeError, OnlineJob, check_pairing, make_strategy, run_online_job, zscore
from vlaprobe.probes import RidgeProbe
from vlaprobe.reporting.tables import online_tables
from vlaprobe.stats import mcnemar_exact

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

TASK = "turn_on_the_stove"


def _combined(rewards, scores):
    """Procedure 1's fallback from scipy: argmax of z(reward) + z(score), a set with no spread counting 0."""
    from scipy.stats import zscore as sz

    z = [np.nan_to_num(sz(np.asarray(v, float)), nan=0.0) for v in (rewards, scores)]
    return int(np.argmax(z[0] + z[1]))


def test_selection_rules_against_independent_expectations():
    """Hand-built candidate sets where the combined winner is neither the reward's nor the score's winner,
    so each strategy's rule is told apart from the others (expectations from scipy and numpy)."""
    value, probe_only, reward_only = (make_strategy(s) for s in ("value", "probe_only", "reward_only"))
    rewards, scores = np.array([0.0, 2.0, 3.0, 1.0]), np.array([3.0, 2.2, -1.0, 0.5])
    none = np.zeros(4, bool)
    assert (_combined(rewards, scores), int(np.argmax(rewards)), int(np.argmax(scores))) == (1, 2, 0)
    assert value.rank(none, rewards, scores) == 1
    assert probe_only.rank(none, rewards, scores) == 0 and reward_only.rank(none, rewards, scores) == 2
    late = np.array([False, False, True, True])  # candidate 1 would win the fallback but did not succeed
    assert value.rank(late, rewards, scores) == 3 and probe_only.rank(late, rewards, scores) == 3
    assert reward_only.rank(late, rewards, scores) == 2
    assert value.rank(np.ones(4, bool), np.zeros(4), np.zeros(4)) == 0  # all tied: the lowest index


def test_selection_rules():
    value, probe_only, reward_only = (make_strategy(s) for s in ("value", "probe_only", "reward_only"))
    ok = np.array([False, True, False, True])
    rewards = np.array([0.0, 1.0, 5.0, 1.0])
    scores = np.array([9.0, 0.2, 0.1, 0.7])
    assert value.rank(ok, rewards, scores) == 3  # successful candidates first, then the largest score
    none = np.zeros(4, bool)
    assert value.rank(none, rewards, scores) == _combined(rewards, scores)
    assert value.rank(none, np.zeros(4), scores) == 0  # zero-variance reward contributes nothing
    assert np.array_equal(zscore(np.ones(3)), np.zeros(3))
    assert probe_only.rank(none, rewards, scores) == 0 and reward_only.rank(none, rewards, scores) == 2
    assert reward_only.rank(ok, rewards, scores) == 1  # first of the tied successful rewards
    with pytest.raises(ValueError, match="known strategies"):
        make_strategy("beam")


@pytest.fixture(scope="module")
def probe_file(tmp_path_factory):
    """A real fitted ridge probe over proprioception (15-d), fitted on random rows: a cheap online scorer."""
    rng = np.random.default_rng(0)
    X = rng.standard_normal((300, 15))
    path = tmp_path_factory.mktemp("probe") / "probe.npz"
    probe = RidgeProbe(cv=2).fit(X, X[:, 0] - X[:, 7] + 0.1 * rng.standard_normal(300), np.arange(300) % 6)
    np.savez(path, **probe.state())
    return str(path)


def job(strategy, probe_file=None, episodes=1, **kw):
    probe = {"backbone": {"name": "proprio", "kind": "proprio"}, "layer": "features", "path": probe_file}
    base = dict(
        family="f",
        server="s1",
        server_seed=1111,
        suite="libero_goal",
        task=TASK,
        strategy=strategy,
        episodes=episodes,
        K=3,
        h=5,
        policy_options={"temperature": 3.0},
        height=64,
        width=64,
        max_steps=25,
        settle_steps=2,
        probe=probe if probe_file else None,
    )
    return OnlineJob(**{**base, **kw})


TIMING = ["wall_s", "policy_s", "sim_s", "render_s", "features_s", "scoring_s"]


def test_value_episode_is_deterministic_and_shares_candidates_with_random(probe_file, tmp_path, env_factory):
    b = tmp_path / "b.parquet"
    run_online_job(
        job("value", probe_file, episodes=2, max_steps=15), str(b), str(tmp_path / "b.replans.parquet")
    )
    ra = pl.read_parquet(tmp_path / "b.replans.parquet").filter(pl.col("episode_index") == 0)
    assert pl.read_parquet(b)["render_quality"].to_list() == ["libero"] * 2
    assert pl.read_parquet(b)["observation_timing"].to_list() == ["fresh"] * 2
    assert ra.height == 3 and ra["scores"].list.len().to_list() == [3] * 3
    assert len(set(ra["chosen"])) > 1 or len({tuple(s) for s in ra["scores"]}) > 1
    # every replan without a successful candidate chose Procedure 1's fallback winner, recomputed with scipy
    fallback = ra.filter(pl.col("n_success") == 0)
    assert fallback.height >= 2
    for r in fallback.iter_rows(named=True):
        assert r["chosen"] == _combined(r["rewards"], r["scores"]), r
    with pytest.raises(ValueError, match="needs a probe"):
        job("value")
    # the two episodes again, with the K branches spread over 2 processes (a worker env follows each episode):
    # the same episodes and replans bit for bit (so also a rerun reproduces them)
    c = tmp_path / "c.parquet"
    run_online_job(
        job("value", probe_file, episodes=2, max_steps=15, branch_workers=2),
        str(c),
        str(tmp_path / "c.replans.parquet"),
    )
    assert (
        pl.read_parquet(c).drop(TIMING).equals(pl.read_parquet(b).drop(TIMING))
        and pl.read_parquet(c).height == 2
    )
    assert pl.read_parquet(tmp_path / "c.replans.parquet").equals(
        pl.read_parquet(tmp_path / "b.replans.parquet")
    )
    # a filmstrip re-runs an episode to its last shown replan: replaying the job's choices at the others (no
    # branches) stands in the state branching again does, so the shown replan's frames and numbers are equal
    from vlaprobe.reporting.filmstrips import capture_episode, check_reproduced

    table = pl.read_parquet(tmp_path / "b.replans.parquet")
    chosen = dict(zip(ra["replan"], ra["chosen"]))
    full_rows, full = capture_episode(job("value", probe_file, max_steps=15), 0, {2})
    rows, replayed = capture_episode(job("value", probe_file, max_steps=15), 0, {2}, chosen)
    check_reproduced(full_rows, table, 0, "b", last_replan=2)
    check_reproduced(rows, table, 0, "b", last_replan=2, shown={2})
    assert [r["scores"] for r in rows] == [[], [], ra["scores"][2].to_list()]  # replan 2 alone branched again
    assert replayed[2]["scores"] == full[2]["scores"] and replayed[2]["chosen"] == full[2]["chosen"]
    assert all(np.array_equal(a, b) for a, b in zip(replayed[2]["images"], full[2]["images"], strict=True))


def test_branch_pool_returns_the_serial_branches_images_included(env_factory):
    """Spread unevenly over 2 processes (3 candidates), the branches of one replan are the serial loop's:
    rewards, outcomes, end observations with their rendered images; committing a branch that ran in a worker
    leaves the live env in the serial branch's exact end state. (Online jobs never start more workers than
    candidates: ``run_online_job``.)"""
    from vlaprobe.episodes import EpisodeJob
    from vlaprobe.online.branches import BranchPool, _run

    env = env_factory(TASK)
    job = EpisodeJob(
        suite="libero_goal",
        task=TASK,
        height=64,
        width=64,
        max_steps=env.max_steps,
        settle_steps=env.settle_steps,
    )
    rng = np.random.default_rng(0)
    cands = [np.concatenate([rng.uniform(-0.8, 0.8, (5, 6)), -np.ones((5, 1))], axis=1) for _ in range(3)]
    env.reset(0, 5)
    serial = _run(env, cands, {"sim_s": 0.0, "render_s": 0.0})
    ends = []
    for b in serial:
        env.restore(b.end, render=False)
        ends.append(env.sim_state())
    assert len({e.tobytes() for e in ends}) == 3
    for workers in (2,):
        env.reset(0, 5)
        with BranchPool(job, workers) as pool:
            branches, _ = pool.branch(env, cands)
            for a, b in zip(serial, branches):
                assert (a.reward, a.success) == (b.reward, b.success)
                for key in ("t", "proprio", "object_state", "action_history"):
                    assert np.array_equal(np.asarray(a.obs[key]), np.asarray(b.obs[key])), key
                assert np.array_equal(a.obs["images"]["agentview"], b.obs["images"]["agentview"])
            assert branches[1].end is None  # candidate 1 ran in a worker
            _, obs = pool.commit(env, cands, branches, 1)
            assert np.array_equal(env.sim_state(), ends[1]) and obs["t"] == serial[1].obs["t"]


class Recording:
    """A policy that records every chunk the strategy draws from it (all else passes through)."""

    def __init__(self, policy):
        self.policy, self.chunks = policy, []

    def sample_chunk(self, obs, rng):
        self.chunks.append(self.policy.sample_chunk(obs, rng))
        return self.chunks[-1]

    def __getattr__(self, name):
        return getattr(self.policy, name)


def test_random_and_value_draw_the_same_candidates_inside_their_replans(probe_file, env_factory):
    """From one snapshot and policy state, the chunks ``random`` draws inside its replan are exactly those
    ``value`` draws and branches; random's pick is one of them."""
    from vlaprobe.episodes import start_episode
    from vlaprobe.online.scorer import ProbeScorer
    from vlaprobe.policies import make_policy

    env = env_factory(TASK, max_steps=25)
    policy = make_policy("scripted_expert", TASK, temperature=3.0)
    obs, seed, _ = start_episode(env, policy, "libero_goal", TASK, 1111, 0)
    snap, state = env.snapshot(), policy.save_state()
    scorer = ProbeScorer(
        {"name": "proprio", "kind": "proprio"}, "features", probe_file, "libero_goal", TASK, env.instruction
    )
    drawn = {}
    for name in ("random", "value"):
        env.restore(snap, render=False)
        policy.load_state(state)
        rec = Recording(policy)
        plan = make_strategy(name).replan(env, rec, obs, seed, 2, 4, 5, scorer)
        drawn[name] = (rec.chunks, plan)
    (rand, rplan), (val, vplan) = drawn["random"], drawn["value"]
    assert len(rand) == len(val) == 4 and len({c.tobytes() for c in val}) == 4
    assert all(np.array_equal(a, b) for a, b in zip(rand, val))
    assert np.array_equal(rplan.prefix, val[rplan.chosen][:5]) and np.array_equal(
        vplan.prefix, val[vplan.chosen][:5]
    )


@pytest.mark.workflow
def test_killed_job_resumes_without_losing_or_duplicating_episodes(tmp_path, root):
    whole = tmp_path / "whole.parquet"
    run_online_job(job("random", episodes=3), str(whole), str(tmp_path / "whole.replans.parquet"))
    out = tmp_path / "killed.parquet"
    marker = tmp_path / "in_episode_1"
    # The child holds at the start of episode 1 (after episode 0 is journaled) until it is killed: the kill
    # lands at a known point however fast the machine is.
    # test_online is imported from its own directory: `tests` may name another package in site-packages
    # (flow_matching 1.0.10's wheel installs one)
    script = (
        f"import pathlib, sys, time; sys.path.insert(0, {os.path.dirname(os.path.abspath(__file__))!r})\n"
        f"import vlaprobe.online.job as m; from test_online import job\n"
        f"real = m.run_online_episode\n"
        f"def held(env, policy, strategy, j, i, *args):\n"
        f"    if i == 1:\n"
        f"        pathlib.Path({str(marker)!r}).touch(); time.sleep(600)\n"
        f"    return real(env, policy, strategy, j, i, *args)\n"
        f"m.run_online_episode = held\n"
        f"m.run_online_job(job('random', episodes=3), {str(out)!r}, {str(tmp_path / 'killed.replans.parquet')!r})"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        cwd=root,
        env={**os.environ, "PYTHONPATH": str(root)},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    journal = tmp_path / "killed.parquet.journal"
    deadline = time.time() + 240
    while time.time() < deadline and not marker.exists() and proc.poll() is None:
        time.sleep(0.1)
    assert marker.exists(), "the job never reached episode 1"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert len(list(journal.glob("episode_*.parquet"))) == 1 and not out.exists()
    run_online_job(job("random", episodes=3), str(out), str(tmp_path / "killed.replans.parquet"))
    got, want = pl.read_parquet(out).drop(TIMING), pl.read_parquet(whole).drop(TIMING)
    assert got["episode_index"].to_list() == [0, 1, 2] and got.equals(want)
    assert pl.read_parquet(tmp_path / "killed.replans.parquet").equals(
        pl.read_parquet(tmp_path / "whole.replans.parquet")
    )


def records(successes: dict[str, list[int]], family="f", task="t"):
    rows = []
    for strategy, succ in successes.items():
        for i, s in enumerate(succ):
            rows.append(
                {
                    "family": family,
                    "server": f"s{i % 3}",
                    "server_seed": 1111 * (i % 3 + 1),
                    "suite": "x",
                    "task": task,
                    "episode_index": i // 3,
                    "episode_seed": 1000 + i,
                    "init_index": i,
                    "strategy": strategy,
                    "K": 16,
                    "h": 5,
                    "temperature": 1.0,
                    "success": bool(s),
                    "steps": 100,
                    "replans": 20,
                    "wall_s": {"greedy": 1.0, "random": 10.0, "value": 20.0}[strategy],
                    "policy_s": 0.0,
                    "sim_s": 0.0,
                    "render_s": 0.0,
                    "features_s": 0.0,
                    "scoring_s": 0.0,
                    "file": "f.parquet",
                }
            )
    return pl.DataFrame(rows)


def test_merge_statistics_and_refusals():
    rng = np.random.default_rng(0)
    g, r, v = (rng.random(60) < p for p in (0.3, 0.35, 0.5))
    df = records({"greedy": g, "random": r, "value": v})
    check_pairing(df)
    tables = online_tables(df.drop("file"), n_boot=500)
    row = tables["contrasts"].filter((pl.col("b") == "random") & (pl.col("task") == "t")).row(0, named=True)
    assert np.isclose(row["diff_pts"], 100 * (v.mean() - r.mean()))
    assert row["mcnemar_p"] == mcnemar_exact(int((v & ~r).sum()), int((~v & r).sum()))
    t3 = tables["table3"].filter(pl.col("task") == "t").row(0, named=True)
    assert t3["value"] == f"{v.sum()}/60 ({100 * v.mean():.1f}%)" and np.isclose(
        t3["wall_value_over_random"], 2.0
    )
    assert tables["regime"]["ceiling"].to_list() == [False]
    # A K sweep is a set of families: Table 3 tells them apart by K (and temperature).
    sweep = pl.concat(
        [df, records({"random": r, "value": g}, family="k8").with_columns(pl.lit(8, pl.Int64).alias("K"))]
    )
    t3 = online_tables(sweep.drop("file"), n_boot=200)["table3"].filter(pl.col("task") == "t")
    assert dict(zip(t3["family"], t3["K"])) == {"f": 16, "k8": 8} and t3["temperature"].to_list() == [
        1.0,
        1.0,
    ]
    with pytest.raises(MergeError, match="duplicated paired unit"):
        check_pairing(pl.concat([df, df.head(1)]))
    with pytest.raises(MergeError, match="lacks paired units"):
        check_pairing(df.filter(~((pl.col("strategy") == "value") & (pl.col("episode_index") == 3))))
    with pytest.raises(MergeError, match="episode seeds differ"):
        check_pairing(
            df.with_columns(
                pl.when(pl.col("strategy") == "value")
                .then(pl.col("episode_seed") + 1)
                .otherwise(pl.col("episode_seed"))
                .alias("episode_seed")
            )
        )
    with pytest.raises(MergeError, match="render qualities differ"):
        check_pairing(
            df.with_columns(
                pl.when(pl.col("strategy") == "value")
                .then(pl.lit("fast"))
                .otherwise(pl.lit("libero"))
                .alias("render_quality")
            )
        )


def test_two_task_merge_pools_units_against_numpy_scipy_and_statsmodels():
    """The pooled ``all`` rows of a two-task family: rates with Wilson intervals, the paired difference, its
    bootstrap interval, McNemar and Fisher over the units of both tasks, and minutes per extra success."""
    from scipy.stats import binomtest, bootstrap, fisher_exact
    from statsmodels.stats.proportion import proportion_confint

    rng = np.random.default_rng(7)
    succ = {
        t: {s: rng.random(45) < p for s, p in (("greedy", 0.3), ("random", q), ("value", q + 0.25))}
        for t, q in (("a", 0.2), ("b", 0.5))
    }
    df = pl.concat([records(succ[t], task=t) for t in ("a", "b")])
    check_pairing(df)
    tables = online_tables(df.drop("file"), n_boot=20000)
    v, r = (np.concatenate([succ["a"][s], succ["b"][s]]) for s in ("value", "random"))
    row = tables["contrasts"].filter((pl.col("task") == "all") & (pl.col("b") == "random")).row(0, named=True)
    assert row["pairs"] == 90 and np.isclose(row["diff_pts"], 100 * (v.mean() - r.mean()))
    b, c = int((v & ~r).sum()), int((~v & r).sum())
    assert (row["a_only"], row["b_only"]) == (b, c)
    assert np.isclose(row["mcnemar_p"], binomtest(b, b + c, 0.5).pvalue)
    assert np.isclose(
        row["fisher_p"], fisher_exact([[v.sum(), 90 - v.sum()], [r.sum(), 90 - r.sum()]]).pvalue
    )
    ref = bootstrap(
        (v.astype(float), r.astype(float)),
        lambda x, y: np.mean(x - y),
        paired=True,
        vectorized=False,
        n_resamples=20000,
        method="percentile",
        random_state=1,
    ).confidence_interval
    assert abs(row["boot_lo_pts"] - 100 * ref.low) < 1.5 and abs(row["boot_hi_pts"] - 100 * ref.high) < 1.5
    per = (
        tables["strategies"]
        .filter((pl.col("task") == "all") & (pl.col("strategy") == "value"))
        .row(0, named=True)
    )
    assert per["episodes"] == 90 and per["successes"] == v.sum()
    assert np.allclose(
        (per["wilson_lo"], per["wilson_hi"]), proportion_confint(int(v.sum()), 90, method="wilson")
    )
    compute = tables["compute"].filter(pl.col("task") == "all").row(0, named=True)
    assert np.isclose(
        compute["extra_min_per_extra_success"], (90 * 20.0 - 90 * 10.0) / (v.sum() - r.sum()) / 60
    )
    # where the value strategy's 20 s go: sim 10 s on task a, 6 s on b; pooled, the shares of the summed time
    timed = df.drop("file").with_columns(
        sim_s=pl.when(pl.col("task") == "a").then(10.0).otherwise(6.0),
        render_s=pl.lit(4.0),
        features_s=pl.lit(2.0),
        policy_s=pl.lit(1.0),
        scoring_s=pl.lit(0.2),
    )
    split = dict(online_tables(timed, n_boot=10)["compute"].select("task", "value_time_split").iter_rows())
    assert split == {
        "all": "policy 5%, sim 40%, render 20%, features 10%, scoring 1%, other 24%",
        "a": "policy 5%, sim 50%, render 20%, features 10%, scoring 1%, other 14%",
        "b": "policy 5%, sim 30%, render 20%, features 10%, scoring 1%, other 34%",
    }
    # two servers with one seed: their units are the same episodes, not independent ones
    twin = df.with_columns(
        pl.when(pl.col("server") == "s1")
        .then(pl.col("episode_seed") - 1)
        .otherwise(pl.col("episode_seed"))
        .alias("episode_seed")
    )
    with pytest.raises(MergeError, match="share episode seed"):
        check_pairing(twin)
    for col in ("K", "h"):  # a unit whose strategies ran different K or h is no paired unit
        bad = df.with_columns(
            pl.when((pl.col("strategy") == "value") & (pl.col("episode_index") == 2))
            .then(pl.col(col) * 2)
            .otherwise(pl.col(col))
            .alias(col)
        )
        with pytest.raises(
            MergeError, match={"K": "candidate counts K differ", "h": "prefix lengths h differ"}[col]
        ):
            check_pairing(bad)


def test_regime_screening_is_reproducible_and_paired_like_online_jobs():
    """Same seed, same units: greedy and random give identical outcomes and steps on a rerun; unit i is the
    online job's episode i (its seed and initial state)."""
    from vlaprobe.online.regime import regime_table

    opts = {"turn_on_the_stove": {"temperature": 2.0}}
    a = regime_table("libero_goal", opts, units=2, seed=1111, K=3, h=5, max_steps=25)
    b = regime_table("libero_goal", opts, units=2, seed=1111, K=3, h=5, max_steps=25)
    assert a.drop("wall_s").equals(b.drop("wall_s")) and a.height == 4
    assert a["episode_seed"].to_list() == [
        seeds.episode_seed(1111, "libero_goal", "turn_on_the_stove", i) for i in (0, 0, 1, 1)
    ]
    assert a["init_index"].to_list() == [0, 0, 1, 1] and set(a["strategy"]) == {"greedy", "random"}
    with pytest.raises(ValueError, match="without a probe"):
        regime_table("libero_goal", opts, units=1, strategies=("greedy", "value"))


def test_regime_summary_matches_the_library_statistics():
    """The regime screening's per-task and pooled numbers against statsmodels (Wilson) and scipy (McNemar as
    a binomial test), the bootstrap against numpy on the paired differences."""
    from scipy.stats import binomtest
    from statsmodels.stats.proportion import proportion_confint

    from vlaprobe.online.regime import regime_lines, regime_summary

    rng = np.random.default_rng(3)
    rows = []
    for task, (pg, pr) in {"a": (0.3, 0.4), "b": (0.5, 0.2)}.items():
        g, r = rng.random(40) < pg, rng.random(40) < pr
        rows += [
            {"task": task, "episode_index": i, "strategy": s, "success": bool(v[i])}
            for i in range(40)
            for s, v in (("greedy", g), ("random", r))
        ]
    table = pl.DataFrame(rows)
    out = regime_summary(table, n_boot=2000)
    assert out["task"].to_list() == ["all", "a", "b"] and out["units"].to_list() == [80, 40, 40]
    for row in out.iter_rows(named=True):
        sub = table if row["task"] == "all" else table.filter(pl.col("task") == row["task"])
        g = sub.filter(pl.col("strategy") == "greedy").sort("task", "episode_index")["success"].to_numpy()
        r = sub.filter(pl.col("strategy") == "random").sort("task", "episode_index")["success"].to_numpy()
        assert row["greedy_successes"] == g.sum() and row["random_successes"] == r.sum()
        lo, hi = proportion_confint(int(r.sum()), len(r), method="wilson")
        assert np.isclose(row["random_lo"], lo) and np.isclose(row["random_hi"], hi)
        assert np.isclose(row["random_minus_greedy_pts"], 100 * (r.mean() - g.mean()))
        b, c = int((g & ~r).sum()), int((~g & r).sum())
        assert np.isclose(row["random_mcnemar_p"], binomtest(b, b + c, 0.5).pvalue if b + c else 1.0)
        d = r.astype(float) - g.astype(float)
        se = d.std(ddof=1) / np.sqrt(len(d))  # the percentile interval is close to the normal one here
        assert abs(row["random_minus_greedy_lo"] - 100 * (d.mean() - 1.96 * se)) < 100 * se * 0.3
        assert abs(row["random_minus_greedy_hi"] - 100 * (d.mean() + 1.96 * se)) < 100 * se * 0.3
    assert regime_lines(out)[1].startswith("a: 40 units; greedy ")


def test_scorer_diagnostic_auc_and_top_pick_against_scikit_learn():
    """AUC of probe scores against branch success on mixed replans equals scikit-learn's roc_auc_score (ties
    included); all-success or all-failure replans are left out; the top pick is the highest score's branch.
    The summary's intervals resample episodes, and are left out where too few episodes have mixed replans."""
    from sklearn.metrics import roc_auc_score

    from vlaprobe.online.diagnostic import diagnostic_summary, scorer_diagnostic

    rng = np.random.default_rng(0)
    rows = []
    for r in range(24):  # 12 episodes of 2 replans
        y = list(rng.random(8) < 0.4) if r != 2 else [True] * 8
        s = list(np.round(rng.normal(size=8), 1))  # rounding makes ties
        rows.append(
            {
                "task": "t",
                "init_index": r // 2,
                "episode_seed": 100 + r // 2,
                "greedy_success": False,
                "replan": r,
                "phase": f"p{r % 2}",
                "K": 8,
                "rescued": int(sum(y)),
                "outcomes": y,
                "scores": s,
            }
        )
    table = pl.DataFrame(rows)
    diag = scorer_diagnostic(table)
    per = diag.filter(pl.col("phase") != "all")
    mixed = [row for row in rows if 0 < sum(row["outcomes"]) < 8]
    assert per.height == len(mixed) and 2 not in per["replan"].to_list()
    for got, row in zip(per.iter_rows(named=True), mixed):
        assert np.isclose(got["auc"], roc_auc_score(row["outcomes"], row["scores"]))
        assert got["top_pick_success"] == row["outcomes"][int(np.argmax(row["scores"]))]
        assert np.isclose(got["mean_success"], np.mean(row["outcomes"]))
    pooled = diag.filter(pl.col("phase") == "all").row(0, named=True)
    assert np.isclose(pooled["auc"], per["auc"].mean()) and pooled["replan"] == len(mixed)
    summary = diagnostic_summary({("f", "t"): table}).row(0, named=True)
    assert summary["replans_branched"] == 24 and summary["mixed_replans"] == len(mixed)
    assert summary["replans_rescuing"] == sum(sum(r["outcomes"]) > 0 for r in rows)
    episodes = len({row["episode_seed"] for row in mixed})
    assert (
        summary["states"] == 12
        and summary["episodes_mixed"] == episodes >= 10
        and summary["stopped_by"] is None
    )
    assert np.isclose(summary["mean_auc"], per["auc"].mean())
    assert summary["auc_lo"] <= summary["mean_auc"] <= summary["auc_hi"] and 0 < summary["p_auc"] <= 1
    gain = per["top_pick_success"].mean() - per["mean_success"].mean()
    assert np.isclose(summary["top_minus_mean"], gain)
    assert summary["top_minus_mean_lo"] <= gain <= summary["top_minus_mean_hi"]
    # two tasks of a family: a pooled row over both, its evidence over both tasks' mixed replans, and what
    # stopped each task's sample (12 states of at most 12, and 2 mixed replans asked for: the target)
    other = table.with_columns(pl.lit("u").alias("task"))
    both = diagnostic_summary({("f", "t"): table, ("f", "u"): other}, {"states": 12, "mixed_replans": 2})
    pooled_row = both.filter(pl.col("task") == "all").row(0, named=True)
    assert pooled_row["mixed_replans"] == 2 * len(mixed) and pooled_row["states"] == 24
    assert (
        np.isclose(pooled_row["mean_auc"], per["auc"].mean()) and pooled_row["episodes_mixed"] == 2 * episodes
    )
    assert both["stopped_by"].to_list() == ["target", "target", "target 2"]
    assert diagnostic_summary({("f", "t"): table}, {"states": 13})["stopped_by"].to_list() == [None]
    few = diagnostic_summary({("f", "t"): table.filter(pl.col("init_index") < 3)}).row(0, named=True)
    assert few["mean_auc"] is not None and few["auc_lo"] is None and few["top_minus_mean_hi"] is None


def test_scorer_diagnostic_scores_stored_branch_ends_as_the_inline_scorer_does(tmp_path):
    """The diagnostic's branch job (no probe) stores every branch's end observation; its scoring job scores
    them afterwards. The scored table equals ``rescue_table`` with the probe scoring inline, bit for bit (an
    image probe: the stored PNGs are the frames the inline scorer encodes), and a wrong K is refused."""
    from vlaprobe.online.diagnostic import run_scorer_diagnostic, score_rescue_table
    from vlaprobe.online.rescue import rescue_table, run_rescue_branches
    from vlaprobe.online.scorer import ProbeScorer
    from vlaprobe.sim import get_task
    from vlaprobe.storage import parquet

    rng = np.random.default_rng(1)
    X = rng.standard_normal((200, 8))
    path = tmp_path / "probe.npz"
    np.savez(path, **RidgeProbe(cv=2).fit(X, X[:, 0] - X[:, 3], np.arange(200) % 4).state())
    backbone = {"name": "rp", "kind": "random_projection", "dim": 8}
    settings = _rescue_settings(n_init=1, max_steps=40)
    task, options = settings["task"], settings["policy_options"]
    scorer = ProbeScorer(
        backbone, "features", str(path), "libero_goal", task, get_task("libero_goal", task).instruction
    )
    s = {k: v for k, v in settings.items() if k not in ("suite", "task", "policy_options")}
    inline = rescue_table("libero_goal", task, scorer=scorer, **s, **options)
    branches, ends = tmp_path / "rescue.parquet", tmp_path / "rescue.ends.parquet"
    run_rescue_branches(settings, str(branches), str(ends))
    stored = parquet.read_table(ends)
    assert stored.num_rows == 6 and stored.column("candidate").to_pylist() == [0, 1, 2] * 2
    assert parquet.read_frame(branches)["scores"].null_count() == 2  # unscored
    out = tmp_path / "diag.parquet"
    scoring = {
        "probe": {"backbone": backbone, "layer": "features"},
        "suite": "libero_goal",
        "task": task,
        "camera": "agentview",
    }
    scored = run_scorer_diagnostic(scoring, str(path), str(branches), str(ends), str(out))
    assert inline["scores"].list.len().to_list() == [3, 3]
    assert parquet.read_frame(out).equals(inline) and scored.equals(inline)
    with pytest.raises(
        ValueError, match="2 stored branch ends for K = 3"
    ):  # one end of state 0's first replan lost
        score_rescue_table(inline, stored.slice(1), scorer)


def _rescue_settings(**over):
    """A rescue-branch job small enough for a test: greedy misses the drawer's handle from every state."""
    return (
        dict(
            suite="libero_goal",
            task="open_the_middle_drawer_of_the_cabinet",
            n_init=2,
            K=3,
            h=5,
            points=[0.0, 0.5],
            seed=0,
            max_steps=30,
            policy="scripted_expert",
            policy_options={"temperature": 1.0, "perception_temperature": 12.0},
            camera="agentview",
            height=64,
            width=64,
            render_quality="fast",
            observation_timing="fresh",
        )
        | over
    )


def test_a_rescue_sample_grows_state_by_state_and_a_killed_job_resumes(tmp_path, monkeypatch):
    """The branch job stops where its budget is spent (its states a prefix of the whole sample's), and a job
    that dies after its first state resumes from its journal: only the missing state runs again, and its
    outputs equal an uninterrupted job's; a larger sample resumes a smaller one's journal, another config's
    journal is refused, and a finished job leaves no journal behind."""
    from vlaprobe.online import rescue
    from vlaprobe.online.rescue import run_rescue_branches, stop_reason
    from vlaprobe.storage import parquet
    from vlaprobe.storage.journal import JournalError

    assert stop_reason(2, 5, 40, 9, min_mixed=5) == "target"
    assert stop_reason(2, 4, 40, 9, min_mixed=5, max_branches=40) == "budget"
    assert stop_reason(9, 0, 1, 9) == "states" and stop_reason(8, 0, 1, 9, 5, 99) is None

    whole = run_rescue_branches(
        _rescue_settings(), str(tmp_path / "w.parquet"), str(tmp_path / "w.ends.parquet")
    )
    assert whole["episode_seed"].n_unique() == 2 and not whole["greedy_success"].any()
    budget = run_rescue_branches(
        _rescue_settings(max_branches=1), str(tmp_path / "b.parquet"), str(tmp_path / "b.ends.parquet")
    )
    first = whole.filter(pl.col("episode_seed") == whole["episode_seed"][0])
    assert budget.equals(first)  # one state's branches spend the budget: the sample stops after it

    calls, real = [], rescue._rescue_state

    def dies_at(n):
        def state(env, pol, suite, task, i, **kw):
            calls.append(i)
            if i == n:
                raise KeyboardInterrupt("killed")
            return real(env, pol, suite, task, i, **kw)

        return state

    out, ends = str(tmp_path / "k.parquet"), str(tmp_path / "k.ends.parquet")
    monkeypatch.setattr(rescue, "_rescue_state", dies_at(1))
    with pytest.raises(KeyboardInterrupt):
        run_rescue_branches(_rescue_settings(), out, ends)  # finishes state 0, dies in state 1
    assert calls == [0, 1] and (tmp_path / "k.parquet.journal").is_dir()
    monkeypatch.setattr(rescue, "_rescue_state", dies_at(2))
    with pytest.raises(KeyboardInterrupt):
        run_rescue_branches(_rescue_settings(n_init=3), out, ends)  # a larger sample resumes it
    assert calls == [0, 1, 1, 2]
    with pytest.raises(JournalError, match="other settings"):
        run_rescue_branches(_rescue_settings(seed=1), out, ends)
    monkeypatch.setattr(rescue, "_rescue_state", dies_at(-1))
    resumed = run_rescue_branches(_rescue_settings(), out, ends)  # both states journaled: none runs
    assert calls == [0, 1, 1, 2] and resumed.equals(whole)
    assert parquet.read_table(ends).equals(parquet.read_table(str(tmp_path / "w.ends.parquet")))
    assert not list(tmp_path.glob("*.journal"))


@pytest.mark.workflow
def test_sigkilled_workflow_resumes_the_online_job(root, tiny_config, tmp_path):
    """`snakemake` killed with SIGKILL mid-job (no cleanup at all), then rerun: the job resumes after its
    journaled episodes, and its tables equal an uninterrupted run's."""
    import yaml
    from smk import smk, smk_command

    cfg = yaml.safe_load(tiny_config.read_text())
    cfg["online"]["families"][0].update(episodes_per_server=3, strategies=["random"])
    cfg["online"]["families"][0].pop("design")  # its contrasts need the strategies left out here
    config = tmp_path / "three.yaml"
    config.write_text(yaml.safe_dump(cfg))
    target = "results/online/tiny/s1/turn_on_the_stove/random.parquet"
    args = [target, "--cores", "1", "--configfile", str(config)]  # target first: --configfile takes a list
    whole = tmp_path / "whole"
    smk(root, whole, *args)

    killed = tmp_path / "killed"
    killed.mkdir()
    proc = subprocess.Popen(
        smk_command(root, killed, *args),
        cwd=root,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    journal = killed / f"{target}.journal"
    deadline = time.time() + 300
    while time.time() < deadline and len(list(journal.glob("episode_*.parquet"))) < 1 and proc.poll() is None:
        time.sleep(0.05)
    # killed as soon as episode 0 is journaled, i.e. early in episode 1 (no sleep that a fast machine outruns)
    os.killpg(proc.pid, signal.SIGKILL)  # snakemake and its job: nothing gets to clean up
    proc.wait()
    kept = len(list(journal.glob("episode_*.parquet")))
    assert 1 <= kept < 3 and not (killed / target).exists()

    smk(root, killed, "--unlock", *args)  # a killed snakemake leaves its lock, as after a crash
    smk(root, killed, *args)  # the workflow profile's rerun-incomplete reruns the job; it resumes
    log = (killed / "results/logs/online/tiny/s1/turn_on_the_stove/random.log").read_text()
    assert f"resuming: {kept} of 3 episodes already journaled" in log
    for suffix in ("", ".replans"):
        path = target.replace(".parquet", f"{suffix}.parquet")
        got, want = pl.read_parquet(killed / path), pl.read_parquet(whole / path)
        drop = [c for c in TIMING if c in got.columns]
        assert got.drop(drop).equals(want.drop(drop)), path
    assert pl.read_parquet(killed / target)["episode_index"].to_list() == [0, 1, 2]


def test_contrasts_with_and_without_a_detectable_effect_stack_into_one_table():
    """The minimal detectable effect is empty where no effect within the discordance reaches 80% power (a
    task of 6 units) and a number where one does (the pooled 90): both kinds of contrast merge."""
    from vlaprobe.stats import mcnemar_mde

    rng = np.random.default_rng(11)
    succ = {
        t: {s: rng.random(n) < p for s, p in (("greedy", 0.3), ("random", 0.3), ("value", 0.6))}
        for t, n in (("small", 6), ("large", 84))
    }
    df = pl.concat([records(succ[t], task=t) for t in ("small", "large")])
    con = online_tables(df.drop("file"), n_boot=200)["contrasts"]
    vr = {r["task"]: r for r in con.filter(pl.col("b") == "random").iter_rows(named=True)}
    assert vr["small"]["mde_80_pts"] is None and con.schema["mde_80_pts"] == pl.Float64
    q = (vr["all"]["a_only"] + vr["all"]["b_only"]) / vr["all"]["pairs"]
    assert vr["all"]["mde_80_pts"] == pytest.approx(100 * mcnemar_mde(90, q))
    from vlaprobe.online.merge import contrast

    small = contrast(records(succ["small"], task="small").drop("file"), "value", "random", 200)
    assert small["mde_80_pts"].null_count() == small.height and small.schema["mde_80_pts"] == pl.Float64
