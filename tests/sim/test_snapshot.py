"""Exact snapshots on the real LIBERO simulator: replaying a prefix from a restored snapshot is bit-identical."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from vlaprobe import seeds

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

TASKS = ["turn_on_the_stove", "open_the_middle_drawer_of_the_cabinet", "put_the_bowl_on_the_plate"]


def integration_state(env) -> np.ndarray:
    """Everything MuJoCo integrates from (qpos, qvel, act, warm-starts, ctrl, applied forces, ...)."""
    m, d = env.sim.model._model, env.sim.data._data
    spec = mujoco.mjtState.mjSTATE_INTEGRATION
    out = np.empty(mujoco.mj_stateSize(m, spec))
    mujoco.mj_getState(m, d, out, spec)
    return out


def python_state(env) -> np.ndarray:
    """The Python-side state that shapes the future: clocks, OSC goals, gripper integrator."""
    raw = env.raw
    robot = raw.robots[0]
    c = robot.controller
    return np.concatenate(
        [
            [raw.timestep, raw.cur_time, env.t],
            c.goal_pos,
            c.goal_ori.ravel(),
            c.torques,
            robot.gripper.current_action,
            robot.torques,
        ]
    ).astype(np.float64)


def observation_vector(obs) -> np.ndarray:
    return np.concatenate([obs["state"], obs["proprio"], obs["object_state"], obs["eef_vel"]]).astype(
        np.float64
    )


@pytest.mark.parametrize("task", TASKS)
def test_replayed_prefixes_are_bit_identical(env_factory, task):
    env = env_factory(task)
    rng = np.random.default_rng(seeds.name_key(task))  # the same actions in every process
    env.reset(init_index=int(rng.integers(env.n_init_states)), seed=int(rng.integers(2**31)))
    pairs = 0
    for _ in range(7):  # 7 snapshot/prefix pairs per task, 21 in all
        for _ in range(int(rng.integers(1, 12))):  # walk the real episode somewhere new
            env.step(rng.uniform(-1, 1, 7), render=False)
        snap = env.snapshot()
        ref_before = integration_state(env)
        ref_obs = observation_vector(env.observe(render=False))
        prefix = rng.uniform(-1, 1, (int(rng.integers(1, 9)), 7))
        prefix[:, 6] = np.sign(prefix[:, 6])  # gripper open/close events inside the prefix
        results = []
        for _ in range(2):
            obs0 = env.restore(snap, render=False)
            assert np.abs(integration_state(env) - ref_before).max() == 0.0
            assert np.abs(observation_vector(obs0) - ref_obs).max() == 0.0
            for a in prefix:
                obs, _, _, _ = env.step(a, render=False)
            obs["images"] = env.render()
            results.append(
                (
                    integration_state(env),
                    python_state(env),
                    observation_vector(obs),
                    obs["images"],
                    env.sim.model.site_rgba.copy(),
                )
            )
        (s1, p1, o1, i1, c1), (s2, p2, o2, i2, c2) = results
        assert np.abs(s1 - s2).max() == 0.0
        assert np.abs(p1 - p2).max() == 0.0
        assert np.abs(o1 - o2).max() == 0.0
        assert np.abs(c1 - c2).max() == 0.0
        assert all(np.array_equal(i1[k], i2[k]) for k in i1)
        env.restore(snap, render=False)  # the real episode continues from the snapshot
        pairs += 1
    assert pairs == 7


def test_restore_matches_the_uninterrupted_episode(env_factory):
    """A branch and restore leave no trace: the real episode continues exactly as if none happened."""
    env = env_factory("open_the_middle_drawer_of_the_cabinet")
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (12, 7))
    env.reset(3, 11)
    for a in actions:
        env.step(a, render=False)
    straight = integration_state(env)
    env.reset(3, 11)
    for i, a in enumerate(actions):
        if i == 6:
            snap = env.snapshot()
            for b in rng.uniform(-1, 1, (5, 7)):
                env.step(b, render=False)
            env.restore(snap, render=False)
        env.step(a, render=False)
    assert np.abs(integration_state(env) - straight).max() == 0.0


def test_successful_branch_does_not_end_the_episode(env_factory):
    """Turning the stove on in a branch: success, burner shown; restore brings back off, hidden, same clock."""
    env = env_factory("turn_on_the_stove")
    env.reset(0, 1)
    for _ in range(3):
        env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]), render=False)
    snap = env.snapshot()
    rgba_before = env.sim.model.site_rgba.copy()
    burner = env.raw.get_object("flat_stove_1").object_properties["vis_site_names"]["burner"]
    t_before, clock_before = env.t, env.raw.timestep

    m = env.sim.model
    env.sim.data.qpos[m.jnt_qposadr[m.joint_name2id("flat_stove_1_button")]] = 1.0  # knob turned on
    _, reward, success, _ = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]), render=False)
    assert success and reward == 1.0
    assert not np.array_equal(env.sim.model.site_rgba, rgba_before)  # the burner flame became visible
    assert env.raw.get_object("flat_stove_1").object_properties["vis_site_names"]["burner"] != burner

    env.restore(snap, render=False)
    assert not env.success
    assert (env.t, env.raw.timestep) == (t_before, clock_before)
    assert np.array_equal(env.sim.model.site_rgba, rgba_before)
    assert env.raw.get_object("flat_stove_1").object_properties["vis_site_names"]["burner"] == burner
    _, _, success, _ = env.step(np.array([0, 0, 0, 0, 0, 0, -1.0]), render=False)  # the episode goes on
    assert not success and env.t == t_before + 1


def test_snapshot_refuses_another_episode(env_factory):
    env = env_factory("put_the_bowl_on_the_plate")
    env.reset(0, 0)
    snap = env.snapshot()
    env.reset(1, 0)
    with pytest.raises(ValueError, match="another episode"):
        env.restore(snap)
