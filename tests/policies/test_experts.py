"""Scripted experts on the real simulator: they solve their tasks greedily, and sampling is seeded."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.policies import EpisodeContext, Policy, ScriptedExpert, ScriptedExpertConfig, make_policy
from vlaprobe.policies.scripted import RECIPES
from vlaprobe.rollouts import run_episode

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator


def start(env, policy, task, init_index=0, ep_seed=123):
    obs = env.reset(init_index, seeds.env_seed(ep_seed))
    policy.reset(EpisodeContext("libero_goal", task, env.instruction, init_index, ep_seed, env))
    return obs


def test_expert_implements_the_policy_protocol():
    expert = make_policy("scripted_expert", "put_the_bowl_on_the_stove", chunk_size=8)
    assert isinstance(expert, Policy) and expert.chunk_size == 8
    with pytest.raises(KeyError, match="experts exist for"):
        make_policy("scripted_expert", "turn_on_the_oven")
    with pytest.raises(KeyError, match="known policies"):
        make_policy("pi0", "put_the_bowl_on_the_stove")
    with pytest.raises(ValueError, match="temperature"):
        make_policy("scripted_expert", "put_the_bowl_on_the_stove", temperature=-1)


@pytest.mark.parametrize("task", sorted(RECIPES))
def test_greedy_expert_solves_its_task(env_factory, task):
    """At temperature 0 every draw is the noise-free recipe: it solves its task."""
    env = env_factory(task, cameras=(), max_steps=300)
    expert = ScriptedExpert(task, ScriptedExpertConfig(temperature=0.0))
    ep = run_episode(
        env,
        expert,
        suite="libero_goal",
        task=task,
        base_seed=7,
        episode_index=1,
        replan_every=5,
        mode="greedy",
        record=False,
    )
    assert ep.success, f"greedy expert failed {task} from initial state 1"


def test_sampling_is_seeded_and_does_not_touch_the_committed_plan(env_factory):
    task = "put_the_bowl_on_the_plate"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    obs = start(env, expert, task)
    greedy = expert.greedy_chunk(obs)
    a = expert.sample_chunk(obs, np.random.default_rng(1))
    b = expert.sample_chunk(obs, np.random.default_rng(1))
    c = expert.sample_chunk(obs, np.random.default_rng(2))
    assert greedy.shape == (10, 7) and a.dtype == np.float32
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c) and not np.array_equal(a, greedy)
    assert np.array_equal(expert.greedy_chunk(obs), greedy)  # K samples later, greedy is unchanged
    assert np.all(np.abs(a) <= 1.0)


def test_executed_sample_is_what_the_expert_continues_from(env_factory):
    """Executing sample k's prefix commits sample k's plan: the next chunk equals a fresh expert's
    continuation after the same prefix (as the online selector will use it)."""
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    obs = start(env, expert, task)
    snap = env.snapshot()
    chunks = [expert.sample_chunk(obs, np.random.default_rng(k)) for k in range(4)]
    for a in chunks[2][:5]:
        after, _, _, _ = env.step(a, render=False)
    chosen_next = expert.sample_chunk(after, np.random.default_rng(9))

    env.restore(snap, render=False)
    solo = ScriptedExpert(task)
    solo.reset(EpisodeContext("libero_goal", task, env.instruction, 0, 123, env))
    solo_obs = env.observe(render=False)
    assert np.array_equal(solo.sample_chunk(solo_obs, np.random.default_rng(2)), chunks[2])
    for a in chunks[2][:5]:
        after2, _, _, _ = env.step(a, render=False)
    assert np.array_equal(solo.sample_chunk(after2, np.random.default_rng(9)), chosen_next)


def test_same_seed_same_episode(env_factory):
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=(), max_steps=60)
    runs = []
    for _ in range(2):
        ep = run_episode(
            env,
            ScriptedExpert(task),
            suite="libero_goal",
            task=task,
            base_seed=99,
            episode_index=3,
            replan_every=5,
            mode="sample",
            record=True,
        )
        runs.append(ep)
    assert runs[0].success == runs[1].success
    assert np.array_equal(np.stack(runs[0].frames["action"]), np.stack(runs[1].frames["action"]))
    assert np.array_equal(np.stack(runs[0].frames["sim_state"]), np.stack(runs[1].frames["sim_state"]))
    other = run_episode(
        env,
        ScriptedExpert(task),
        suite="libero_goal",
        task=task,
        base_seed=100,
        episode_index=3,
        replan_every=5,
        mode="sample",
        record=True,
    )
    assert not np.array_equal(np.stack(other.frames["action"]), np.stack(runs[0].frames["action"]))


def test_perception_error_changes_greedy_chunks_between_episodes(env_factory):
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    a = expert.greedy_chunk(start(env, expert, task, 0, ep_seed=1))
    b = expert.greedy_chunk(start(env, expert, task, 0, ep_seed=2))
    assert not np.array_equal(a, b)


def test_perception_temperature_scales_only_the_perception_error(env_factory):
    """perception_temperature sets the perception error alone: with it at 0 the noise-free chunk is the
    exact recipe whatever the chunk temperature; the chunk temperature still drives every draw."""
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    exact = ScriptedExpert(task, ScriptedExpertConfig(temperature=0.0))
    plan = exact.greedy_chunk(start(env, exact, task))
    assert np.array_equal(
        plan, exact.noise_free_chunk(start(env, exact, task))
    )  # temperature 0: every draw is the plan
    hot = ScriptedExpert(task, ScriptedExpertConfig(temperature=3.0, perception_temperature=0.0))
    assert np.array_equal(hot.noise_free_chunk(start(env, hot, task)), plan)
    assert not np.array_equal(hot.greedy_chunk(start(env, hot, task)), plan)
    blind = ScriptedExpert(task, ScriptedExpertConfig(temperature=0.0, perception_temperature=5.0))
    assert not np.array_equal(blind.greedy_chunk(start(env, blind, task)), plan)
    assert ScriptedExpertConfig(temperature=2.0).perception_scale == pytest.approx(0.004)
    assert ScriptedExpertConfig(
        temperature=2.0, perception_temperature=5.0
    ).perception_scale == pytest.approx(0.01)
    with pytest.raises(ValueError, match="perception_temperature"):
        ScriptedExpertConfig(perception_temperature=-1.0)


def test_saved_state_and_snapshot_replay_a_branch_exactly(env_factory):
    """An env snapshot plus the expert's saved state is a branch point: continuing from it twice (after
    other branches ran) gives the same chunks and the same physics."""
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    obs = start(env, expert, task)
    for _ in range(3):
        for a in expert.greedy_chunk(obs)[:5]:
            obs, _, _, _ = env.step(a, render=False)
    snap, state, branch_obs = env.snapshot(), expert.save_state(), obs

    def branch(seed):
        env.restore(snap, render=False)
        expert.load_state(state)
        o, acts = branch_obs, []
        for a in expert.sample_chunk(o, np.random.default_rng(seed))[:5]:
            o, _, _, _ = env.step(a, render=False)
        for _ in range(4):
            chunk = expert.greedy_chunk(o)[:5]
            acts.append(chunk)
            for a in chunk:
                o, _, _, _ = env.step(a, render=False)
        return np.concatenate(acts), o["eef_pos"].copy()

    first = branch(1)
    other = branch(2)
    again = branch(1)
    assert np.array_equal(first[0], again[0]) and np.array_equal(first[1], again[1])
    assert not np.array_equal(first[0], other[0])


def test_greedy_is_one_seeded_draw_of_the_sampler(env_factory):
    """greedy_chunk is sample_chunk with the generator of (episode seed, greedy stream, step), bit for bit,
    at the policy's own temperature; the noise-free plan is none of the draws an online strategy makes."""
    from vlaprobe.online.strategies import Greedy, sample_candidates

    task = "put_the_wine_bottle_on_the_rack"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task, ScriptedExpertConfig(temperature=2.0))
    obs = start(env, expert, task, ep_seed=41)
    for _ in range(2):  # at t = 0 and after an executed greedy prefix
        t = int(obs["t"])
        draw = expert.sample_chunk(obs, seeds.generator(41, seeds.STREAM_GREEDY_NOISE, t))
        assert np.array_equal(expert.greedy_chunk(obs), draw)
        plan = expert.noise_free_chunk(obs)[:5]
        prefix = Greedy().replan(env, expert, obs, 41, t // 5, 8, 5).prefix
        assert np.array_equal(prefix, draw[:5]) and not np.array_equal(prefix, plan)
        assert all(not np.array_equal(c, plan) for c in sample_candidates(expert, obs, 41, t // 5, 8, 5))
        for a in prefix:
            obs, _, _, _ = env.step(a, render=False)


def test_greedy_and_a_candidate_draw_have_the_same_first_action_marginals(env_factory):
    """Over 200 episode seeds from one initial state, greedy's first action and candidate 0's are draws of
    one distribution (two-sample KS p > 0.01 on every action dimension); each pair shares the episode's
    perception, and the two differ within an episode."""
    from scipy.stats import ks_2samp

    task = "push_the_plate_to_the_front_of_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task, ScriptedExpertConfig(temperature=3.0))
    obs = start(env, expert, task, ep_seed=0)
    greedy, cand = [], []
    for ep_seed in range(200):
        expert.reset(EpisodeContext("libero_goal", task, env.instruction, 0, ep_seed, env))
        greedy.append(expert.greedy_chunk(obs)[0])
        cand.append(expert.sample_chunk(obs, seeds.generator(seeds.candidate_seed(ep_seed, 0, 0)))[0])
    greedy, cand = np.array(greedy), np.array(cand)
    assert not np.array_equal(greedy, cand)
    for d in range(7):
        p = ks_2samp(greedy[:, d], cand[:, d]).pvalue
        assert p > 0.01, f"action dimension {d}: KS p = {p:.4f}"


def test_perception_is_redone_at_every_replan_until_a_gripper_event_commits(env_factory):
    """The perceived grasp point moves between replans (a fresh error each observation, the same for every
    chunk of one observation); once the gripper closes, the grasp anchor stays put."""
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task, ScriptedExpertConfig(temperature=1.0, perception_bias_share=0.0))
    obs = start(env, expert, task, ep_seed=5)
    grasps, phases = [], []
    while env.t < 200 and not obs["success"]:
        chunk = expert.greedy_chunk(obs)
        phases.append(expert.phase)
        grasps.append(np.array(expert._runner.state.anchor.get("grasp", np.full(3, np.nan))))
        for a in chunk[:5]:
            obs, _, _, _ = env.step(a, render=False)
    phases, grasps = np.array(phases), np.array(grasps)
    before = grasps[np.isin(phases, ["above_object", "descend"])]
    after = grasps[np.isin(phases, ["lift", "carry", "approach", "lower"])]
    assert len(before) >= 3 and len(after) >= 3
    assert np.all(np.linalg.norm(np.diff(before, axis=0), axis=1) > 0)  # re-derived at every replan
    assert np.all(after == after[0])  # committed by the grasp
    # one observation, one perception: the error of an object is a function of (episode, step, object)
    expert.greedy_chunk(obs)
    e1 = expert._error("akita_black_bowl_1_main").copy()
    expert.sample_chunk(obs, np.random.default_rng(0))
    assert np.array_equal(expert._error("akita_black_bowl_1_main"), e1)
    fixed = ScriptedExpert(task, ScriptedExpertConfig(temperature=1.0, perception_bias_share=1.0))
    o = start(env, fixed, task, ep_seed=5)
    fixed.greedy_chunk(o)
    first = fixed._error("akita_black_bowl_1_main").copy()
    for a in fixed.greedy_chunk(o)[:5]:
        o, _, _, _ = env.step(a, render=False)
    fixed.greedy_chunk(o)
    assert np.array_equal(fixed._error("akita_black_bowl_1_main"), first)  # all bias: the same every replan
    with pytest.raises(ValueError, match="perception_bias_share"):
        ScriptedExpertConfig(perception_bias_share=1.5)


def test_rescue_table_counts_branches_that_succeed_after_greedy_fails(env_factory):
    from vlaprobe.online.rescue import rescue_table

    # The drawer with a large perception error: greedy misses the handle from state 0; K sampled prefixes
    # are branched at the start and followed by greedy decoding. One physics-only env serves every call.
    env = env_factory("open_the_middle_drawer_of_the_cabinet", cameras=(), max_steps=120)
    table = rescue_table(
        "libero_goal",
        "open_the_middle_drawer_of_the_cabinet",
        n_init=1,
        K=3,
        points=(0.0,),
        temperature=1.0,
        perception_temperature=12.0,
        env=env,
    )
    row = table.row(0, named=True)
    assert table.height == 1 and row["K"] == 3
    assert not row["greedy_success"] and row["replan"] == 0 and len(row["outcomes"]) == 3
    assert row["rescued"] == sum(row["outcomes"]) and row["phase"] == "tilt_and_approach"
    # Each branch's outcome from a fresh episode (no snapshot, no saved state): candidate k's prefix, then
    # the policy's own greedy decoding to the cap.
    from vlaprobe.episodes import start_episode
    from vlaprobe.online.strategies import sample_candidates

    fresh = []
    for k in range(3):
        pol = make_policy(
            "scripted_expert",
            "open_the_middle_drawer_of_the_cabinet",
            temperature=1.0,
            perception_temperature=12.0,
        )
        obs, ep_seed, _ = start_episode(
            env, pol, "libero_goal", "open_the_middle_drawer_of_the_cabinet", 0, 0
        )
        obs, _, ok, done = env.run_prefix(sample_candidates(pol, obs, ep_seed, 0, 3, 5)[k])
        while not (ok or done):
            obs, _, ok, done = env.run_prefix(pol.greedy_chunk(obs)[:5])
        fresh.append(ok)
    assert row["outcomes"] == fresh  # (so a rerun of the table reproduces it: every draw is seeded)
    # Default branch points: the replans whose greedy prefix enters a new recipe phase (several per episode).
    entries = rescue_table(
        "libero_goal",
        "open_the_middle_drawer_of_the_cabinet",
        n_init=1,
        K=0,
        temperature=1.0,
        perception_temperature=12.0,
        env=env,
    )
    assert (
        entries.height >= 3
        and entries["replan"].is_sorted()
        and entries["replan"].n_unique() == entries.height
    )
    clean = rescue_table(
        "libero_goal",
        "open_the_middle_drawer_of_the_cabinet",
        n_init=1,
        K=3,
        points=(0.0,),
        temperature=0.0,
        env=env_factory("open_the_middle_drawer_of_the_cabinet", cameras=()),
    )
    assert clean["greedy_success"].to_list() == [True] and clean["rescued"].to_list() == [None]


def test_candidate_k_does_not_depend_on_K(env_factory):
    """Candidate k of a replan is drawn from (episode seed, replan, k) alone: the first 3 of K = 6 are the
    3 of K = 3, so K sweeps nest their candidate sets."""
    from vlaprobe.online.strategies import sample_candidates

    task = "put_the_bowl_on_the_plate"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    obs = start(env, expert, task)
    three, six = sample_candidates(expert, obs, 123, 4, 3, 5), sample_candidates(expert, obs, 123, 4, 6, 5)
    assert all(np.array_equal(a, b) for a, b in zip(three, six[:3]))
    assert len({c.tobytes() for c in six}) == 6
