"""Scripted experts on the real simulator: they solve their tasks greedily, and sampling is seeded."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.policies import EpisodeContext, Policy, ScriptedExpert, ScriptedExpertConfig, make_policy
from vlaprobe.policies.scripted import RECIPES
from vlaprobe.rollouts import run_episode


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
    env = env_factory(task, cameras=(), max_steps=300)
    expert = ScriptedExpert(task)
    ep = run_episode(env, expert, suite="libero_goal", task=task, episode_index=0, ep_seed=7, init_index=1,
                     replan_every=5, mode="greedy", record=False)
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
        ep = run_episode(env, ScriptedExpert(task), suite="libero_goal", task=task, episode_index=3, ep_seed=99,
                         init_index=3, replan_every=5, mode="sample", record=True)
        runs.append(ep)
    assert runs[0].success == runs[1].success
    assert np.array_equal(np.stack(runs[0].frames["action"]), np.stack(runs[1].frames["action"]))
    assert np.array_equal(np.stack(runs[0].frames["sim_state"]), np.stack(runs[1].frames["sim_state"]))
    other = run_episode(env, ScriptedExpert(task), suite="libero_goal", task=task, episode_index=3, ep_seed=100,
                        init_index=3, replan_every=5, mode="sample", record=True)
    assert not np.array_equal(np.stack(other.frames["action"]), np.stack(runs[0].frames["action"]))


def test_perception_error_changes_greedy_chunks_between_episodes(env_factory):
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    expert = ScriptedExpert(task)
    a = expert.greedy_chunk(start(env, expert, task, 0, ep_seed=1))
    b = expert.greedy_chunk(start(env, expert, task, 0, ep_seed=2))
    assert not np.array_equal(a, b)


def test_perception_temperature_scales_only_the_perception_error(env_factory):
    """perception_temperature sets the greedy chunk's error alone: with it at 0 the greedy chunk is the
    noise-free recipe whatever the chunk temperature; sampled chunks keep the chunk temperature."""
    task = "put_the_bowl_on_the_stove"
    env = env_factory(task, cameras=())
    exact = ScriptedExpert(task, ScriptedExpertConfig(temperature=0.0))
    hot = ScriptedExpert(task, ScriptedExpertConfig(temperature=3.0, perception_temperature=0.0))
    assert np.array_equal(exact.greedy_chunk(start(env, exact, task)), hot.greedy_chunk(start(env, hot, task)))
    blind = ScriptedExpert(task, ScriptedExpertConfig(temperature=0.0, perception_temperature=5.0))
    assert not np.array_equal(blind.greedy_chunk(start(env, blind, task)), exact.greedy_chunk(start(env, exact, task)))
    assert ScriptedExpertConfig(temperature=2.0).perception_scale == pytest.approx(0.004)
    assert ScriptedExpertConfig(temperature=2.0, perception_temperature=5.0).perception_scale == pytest.approx(0.01)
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


def test_rescue_table_counts_branches_that_succeed_after_greedy_fails():
    from vlaprobe.calibration import rescue_table

    # The drawer with a large perception error: greedy misses the handle from state 0; K sampled prefixes
    # are branched at the start and followed by greedy decoding.
    table = rescue_table("libero_goal", "open_the_middle_drawer_of_the_cabinet", n_init=1, K=3, points=(0.0,),
                         max_steps=120, temperature=1.0, perception_temperature=12.0)
    row = table.row(0, named=True)
    assert table.height == 1 and row["K"] == 3
    assert not row["greedy_success"] and row["replan"] == 0 and 0 <= row["rescued"] <= 3
    again = rescue_table("libero_goal", "open_the_middle_drawer_of_the_cabinet", n_init=1, K=3, points=(0.0,),
                         max_steps=120, temperature=1.0, perception_temperature=12.0)
    assert again.equals(table)
    # Default branch points: the replans whose greedy prefix enters a new recipe phase (several per episode).
    entries = rescue_table("libero_goal", "open_the_middle_drawer_of_the_cabinet", n_init=1, K=0, max_steps=120,
                           temperature=1.0, perception_temperature=12.0)
    assert entries.height >= 3 and entries["replan"].is_sorted() and entries["replan"].n_unique() == entries.height
    clean = rescue_table("libero_goal", "open_the_middle_drawer_of_the_cabinet", n_init=1, K=3, points=(0.0,),
                         temperature=1.0, perception_temperature=0.0)
    assert clean["greedy_success"].to_list() == [True] and clean["rescued"].to_list() == [None]
