"""The LIBERO env: names, episode start, cap, cameras and the image convention, on the real simulator."""

from __future__ import annotations

import numpy as np
import pytest

from vlaprobe import seeds
from vlaprobe.sim import (
    EpisodeOverError,
    RenderBackendError,
    UnknownTaskError,
    check_backend,
    get_task,
    list_suites,
    list_tasks,
    make_env,
)

pytestmark = pytest.mark.sim  # the module's tier: steps the real LIBERO simulator

LIBERO_GOAL = [
    "open_the_middle_drawer_of_the_cabinet",
    "put_the_bowl_on_the_stove",
    "put_the_wine_bottle_on_top_of_the_cabinet",
    "open_the_top_drawer_and_put_the_bowl_inside",
    "put_the_bowl_on_top_of_the_cabinet",
    "push_the_plate_to_the_front_of_the_stove",
    "put_the_cream_cheese_in_the_bowl",
    "turn_on_the_stove",
    "put_the_bowl_on_the_plate",
    "put_the_wine_bottle_on_the_rack",
]


def test_suites_and_tasks_by_name():
    assert {"libero_goal", "libero_spatial", "libero_object", "libero_10"} <= set(list_suites())
    assert list_tasks("libero_goal") == LIBERO_GOAL
    spec = get_task("libero_goal", "turn_on_the_stove")
    assert spec.instruction == "turn on the stove" and spec.n_init_states == 50 and spec.max_steps == 300
    assert get_task("libero_spatial", list_tasks("libero_spatial")[0]).max_steps == 220


def test_unknown_names_list_the_valid_ones():
    with pytest.raises(UnknownTaskError, match="libero_goal"):
        get_task("libero_gaol", "turn_on_the_stove")
    with pytest.raises(UnknownTaskError, match="turn_on_the_stove"):
        make_env("libero_goal", "turn_on_the_oven")


def test_episode_start_cap_and_state(env_factory):
    env = env_factory("put_the_bowl_on_the_stove", max_steps=4)
    obs = env.reset(init_index=2, seed=9)
    assert obs["t"] == 0 and env.t == 0
    assert obs["images"]["agentview"].shape == (64, 64, 3) and obs["images"]["agentview"].dtype == np.uint8
    assert obs["state"].shape == (8,) and obs["proprio"].shape == (15,)
    assert obs["object_state"].shape == (len(env.object_state_names),)
    # openpi/LeRobot state: eef pos, axis-angle, gripper joints; the gripper starts open after settling
    assert np.allclose(obs["state"][:3], obs["eef_pos"], atol=1e-6)
    assert abs(np.linalg.norm(obs["state"][3:6]) - np.pi) < 0.2  # pointing straight down
    for i in range(4):
        obs, reward, success, info = env.step(np.zeros(7), render=i == 3)
        assert set(info) == {"step_s", "render_s"}
    assert obs["t"] == 4 and "agentview" in obs["images"]
    with pytest.raises(EpisodeOverError, match="4 steps"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.reset(0, 0)
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="50 initial states"):
        env.reset(50, 0)


def test_goal_roles_follow_the_bddl_goal(env_factory):
    """object_state ends with the goal in roles: the carried object and its target site, or (an articulated
    goal) the gripper, the fixture and its joint (the stove's knob), read from the live simulator."""
    env = env_factory("put_the_bowl_on_the_stove")
    obs = env.reset(1, 0)
    at = {n: i for i, n in enumerate(env.object_state_names)}
    goal = lambda role: obs["object_state"][[at[f"goal/{role}/{c}"] for c in "xyz"]]
    assert np.allclose(goal("carried"), env.scene.body_pos("akita_black_bowl_1_main"), atol=1e-6)
    assert np.allclose(goal("target"), env.scene.site_pos("flat_stove_1_cook_region"), atol=1e-6)
    assert obs["object_state"][at["goal/joint"]] == 0.0
    env = env_factory("turn_on_the_stove")  # the env the online tests use too
    obs = env.reset(1, 0)
    for _ in range(3):
        obs, *_ = env.step(np.array([0.3, 0, 0, 0, 0, 0, -1.0]), render=False)
    at = {n: i for i, n in enumerate(env.object_state_names)}
    state = obs["object_state"]
    assert np.allclose(state[[at[f"goal/carried/{c}"] for c in "xyz"]], obs["eef_pos"], atol=1e-6)
    assert np.allclose(
        state[[at[f"goal/target/{c}"] for c in "xyz"]], env.scene.body_pos("flat_stove_1_main"), atol=1e-6
    )
    assert np.isclose(state[at["goal/joint"]], env.scene.joint_qpos("flat_stove_1_button"), atol=1e-6)


def test_fast_render_quality_drops_reflections_and_msaa_after_every_reset(env_factory):
    """``fast`` renders the same physics state without reflections or MSAA, through LIBERO's rebuilds of the
    simulator at each reset; ``libero`` keeps LIBERO's own renderer settings."""
    import mujoco

    libero = env_factory("put_the_bowl_on_the_stove")
    before = libero.reset(3, 5)["images"]["agentview"]
    fast = env_factory("put_the_bowl_on_the_stove", render_quality="fast")
    for index in (
        3,
        4,
    ):  # the first reset rebuilds the MjSim and its render context, the next one is in place
        a, b = libero.reset(index, 5), fast.reset(index, 5)
        assert np.array_equal(libero.sim_state(), fast.sim_state())
        if index == 3:  # a fast env in the same process leaves the other env's renderer alone
            assert np.array_equal(a["images"]["agentview"], before)
            assert np.array_equal(libero.render()["agentview"], before)
        for env, on in ((libero, 1), (fast, 0)):
            ctx = env.sim._render_context_offscreen
            assert ctx.scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] == on
            assert (ctx.con.offSamples > 0) == bool(on)
        diff = np.abs(a["images"]["agentview"].astype(int) - b["images"]["agentview"]).mean()
        assert 0 < diff < 10  # the same scene, a little darker and without antialiasing
    with pytest.raises(ValueError, match="render quality 'pretty'.*libero, fast, lowpoly"):
        make_env("libero_goal", "turn_on_the_stove", render_quality="pretty")


def test_lowpoly_render_quality_simplifies_only_meshes_that_never_collide(env_factory):
    """``lowpoly`` draws fast's scene from clustered visual meshes, made at the rebuild; every colliding
    mesh, every compiled mass and the physics stay LIBERO's bit for bit."""
    import mujoco

    fast = env_factory("put_the_bowl_on_the_stove", render_quality="fast")
    low = env_factory("put_the_bowl_on_the_stove", render_quality="lowpoly")
    rng = np.random.default_rng(0)
    for index in (3, 4):  # a rebuild (clustered at the build), then a reset in place (the clusters stay)
        fast.reset(index, 5), low.reset(index, 5)
        mf, ml = fast.sim.model._model, low.sim.model._model
        assert ml.mesh_facenum.sum() < 0.4 * mf.mesh_facenum.sum()
        colliding = {
            int(ml.geom_dataid[g])
            for g in range(ml.ngeom)
            if ml.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
            and (ml.geom_contype[g] or ml.geom_conaffinity[g])
        }
        assert colliding and all(ml.mesh_facenum[m] == mf.mesh_facenum[m] for m in colliding)
        for name in ("mesh_vert", "body_mass", "body_inertia", "geom_size", "geom_aabb"):
            assert np.array_equal(getattr(mf, name), getattr(ml, name)), name
        for _ in range(15):
            a = np.r_[rng.uniform(-1, 1, 6), 1.0]
            fast.step(a, render=False), low.step(a, render=False)
        assert np.array_equal(fast.sim_state(), low.sim_state())
        diff = np.abs(fast.render()["agentview"].astype(int) - low.render()["agentview"]).mean()
        assert 0 < diff < 5  # the same scene from coarser triangles
        assert low.sim._render_context_offscreen.con.offSamples == 0


def test_mesh_clusters_keep_vertices_orientation_and_colliding_meshes():
    """On a compiled sphere: the visual copy loses most triangles, keeps only original vertices and every kept
    triangle's outward orientation; the colliding copy and a second build's result are unchanged/identical."""
    import mujoco

    from vlaprobe.sim.render import _SIMPLIFIED, simplify_visual_meshes

    # an icosphere of radius 5 cm, subdivided to 5120 triangles
    t = (1 + 5**0.5) / 2
    verts = [
        (-1, t, 0),
        (1, t, 0),
        (-1, -t, 0),
        (1, -t, 0),
        (0, -1, t),
        (0, 1, t),
        (0, -1, -t),
        (0, 1, -t),
        (t, 0, -1),
        (t, 0, 1),
        (-t, 0, -1),
        (-t, 0, 1),
    ]
    faces = [
        (0, 11, 5),
        (0, 5, 1),
        (0, 1, 7),
        (0, 7, 10),
        (0, 10, 11),
        (1, 5, 9),
        (5, 11, 4),
        (11, 10, 2),
        (10, 7, 6),
        (7, 1, 8),
        (3, 9, 4),
        (3, 4, 2),
        (3, 2, 6),
        (3, 6, 8),
        (3, 8, 9),
        (4, 9, 5),
        (2, 4, 11),
        (6, 2, 10),
        (8, 6, 7),
        (9, 8, 1),
    ]
    v = [np.array(p, float) / np.linalg.norm(p) for p in verts]
    for _ in range(4):
        mid: dict = {}

        def half(a, b):
            if (min(a, b), max(a, b)) not in mid:
                p = v[a] + v[b]
                v.append(p / np.linalg.norm(p))
                mid[min(a, b), max(a, b)] = len(v) - 1
            return mid[min(a, b), max(a, b)]

        faces = [
            f
            for a, b, c in faces
            for f in (
                (a, half(a, b), half(c, a)),
                (b, half(b, c), half(a, b)),
                (c, half(c, a), half(b, c)),
                (half(a, b), half(b, c), half(c, a)),
            )
        ]
    vs = " ".join(f"{x:.6f}" for p in v for x in 0.05 * p)
    fs = " ".join(str(i) for f in faces for i in f)
    xml = f"""<mujoco><asset><mesh name="vis" vertex="{vs}" face="{fs}"/><mesh name="col" vertex="{vs}"
        face="{fs}"/></asset><worldbody><body><freejoint/><geom type="mesh" mesh="vis" contype="0"
        conaffinity="0" group="1"/><geom type="mesh" mesh="col"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    before = m.mesh_face.copy()
    mass = m.body_mass.copy()
    left = simplify_visual_meshes(m, 0.008)
    vis, col = m.mesh("vis").id, m.mesh("col").id
    assert left == m.mesh_facenum[vis] < 0.25 * len(faces) and m.mesh_facenum[col] == len(faces)
    fa, va = m.mesh_faceadr[col], m.mesh_vertadr[vis]
    assert np.array_equal(m.mesh_face[fa : fa + len(faces)], before[fa : fa + len(faces)])
    kept = m.mesh_face[m.mesh_faceadr[vis] : m.mesh_faceadr[vis] + left]
    assert kept.min() >= 0 and kept.max() < m.mesh_vertnum[vis]
    tri = m.mesh_vert[va + kept].astype(np.float64)  # (faces, 3 corners, xyz)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    outward = np.einsum("ij,ij->i", normal, tri.mean(axis=1))
    area = np.linalg.norm(normal, axis=1)
    real = area > 0.1 * np.median(area)  # slivers (nearly collinear corners) have no meaningful side
    assert real.mean() > 0.9 and np.all(outward[real] > 0)  # none turned over
    assert len({tuple(sorted(f)) for f in kept.tolist()}) == left  # no triangle twice
    assert np.array_equal(m.body_mass, mass)
    again = mujoco.MjModel.from_xml_string(xml)
    _SIMPLIFIED.clear()  # cluster again, not from the cache: the result is a function of the mesh
    simplify_visual_meshes(again, 0.008)
    assert np.array_equal(again.mesh_face, m.mesh_face) and np.array_equal(again.mesh_facenum, m.mesh_facenum)
    with pytest.raises(ValueError, match="mesh cell must be positive"):
        simplify_visual_meshes(again, 0.0)


def same_expert_episode(one, other, expert, task: str, seed: int, index: int):
    """Episode ``index`` of the expert in two envs of ``task``: the same outcome, every frame (images, states;
    timings aside) and the same final state; returns the first env's episode."""
    from vlaprobe.rollouts import run_episode

    a, b = (
        run_episode(
            env,
            expert,
            suite="libero_goal",
            task=task,
            base_seed=seed,
            episode_index=index,
            replan_every=5,
            mode="sample",
        )
        for env in (one, other)
    )
    assert (a.success, a.T) == (b.success, b.T)
    for key in a.frames:
        if key not in ("step_s", "render_s"):
            assert np.array_equal(np.asarray(a.frames[key]), np.asarray(b.frames[key])), (index, key)
    assert np.array_equal(one.sim_state(), other.sim_state())
    return a


@pytest.mark.parametrize("timing", ["fresh", "stale"])
def test_soft_reset_episodes_equal_rebuilt_ones_bit_for_bit(timing):
    """One env reset in place (the default; its constructor's simulator, never rebuilt) runs consecutive
    expert episodes exactly as an env that rebuilds its simulator at every reset (LIBERO's own): frames,
    images, physics, colours. Turning the stove on
    changes a flag and the burner's colour, and the closed gripper leaves an accumulated action, both of
    which a reset in place must put back; each episode's seed places the fixtures anew."""
    from vlaprobe.policies import ScriptedExpert

    task = "turn_on_the_stove"
    soft, hard = (
        make_env(
            "libero_goal",
            task,
            height=32,
            width=32,
            render_quality="lowpoly",
            observation_timing=timing,
            soft_reset=flag,
        )
        for flag in (True, False)
    )
    expert = ScriptedExpert(task)
    built = soft.sim  # the constructor's simulator: no reset, the first included, rebuilds it
    for i in (0, 1, 0):  # episode 2 repeats episode 0's start after a different episode in between
        a = same_expert_episode(soft, hard, expert, task, seed=3, index=i)
        ms, mh = soft.sim.model._model, hard.sim.model._model
        assert np.array_equal(ms.site_rgba, mh.site_rgba) and np.array_equal(ms.geom_rgba, mh.geom_rgba)
        # the reset's seed places the fixtures in the model: the same seeded draws in both
        assert np.array_equal(ms.body_pos, mh.body_pos) and np.array_equal(ms.body_quat, mh.body_quat)
        assert np.array_equal(soft.render()["agentview"], hard.render()["agentview"])
        assert np.any(soft.raw.robots[0].gripper.current_action != 0)  # what the next reset must clear
    assert soft.raw.hard_reset is False and hard.raw.hard_reset is True and soft.sim is built
    assert a.success  # the stove was turned on, so its flag and colour were live
    for env in (soft, hard):
        env.close()


def test_a_scene_from_the_model_cache_is_the_compiled_scene(tmp_path, monkeypatch, caplog):
    """A simulator job takes its scene's compiled model from the cache (``sim/model_cache.py``) instead of
    compiling the XML again: the stored model saves to the bytes of a fresh compile, and an env built from
    it runs and renders expert episodes exactly as one compiled from the XML. A damaged file is compiled
    again and replaced; an XML naming a relative file is never cached; the oldest models beyond the cap go."""
    import logging
    import os

    import mujoco

    from vlaprobe.policies import ScriptedExpert
    from vlaprobe.sim import model_cache

    def saved(model) -> np.ndarray:
        buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, buf)
        return buf

    task, size = "turn_on_the_stove", dict(height=32, width=32, render_quality="lowpoly")
    monkeypatch.setenv(model_cache.CACHE_ENV, "off")
    compiled = make_env("libero_goal", task, **size)
    assert model_cache.cache_dir() is None
    monkeypatch.setenv(model_cache.CACHE_ENV, str(tmp_path))
    make_env("libero_goal", task, **size).close()  # compiles and stores
    xml = compiled.raw.model.get_xml()
    stored = tmp_path / f"{model_cache.model_key(xml)}.mjb"
    assert [p.name for p in tmp_path.iterdir()] == [stored.name]
    with caplog.at_level(logging.INFO, logger=model_cache.__name__):
        loaded = make_env("libero_goal", task, **size)
    assert any("loaded" in r.message for r in caplog.records)
    assert np.array_equal(
        saved(mujoco.MjModel.from_binary_path(str(stored))), saved(mujoco.MjModel.from_xml_string(xml))
    )
    expert = ScriptedExpert(task)
    for i in (0, 1):
        same_expert_episode(compiled, loaded, expert, task, seed=5, index=i)
    for env in (compiled, loaded):
        env.close()
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning about the damaged file to MUJOCO_LOG.TXT here
    stored.write_bytes(b"not a model")
    again = model_cache.load_or_compile(xml, tmp_path)
    assert stored.stat().st_size == mujoco.mj_sizeModel(again)
    assert model_cache.model_key('<mujoco><asset><mesh file="meshes/a.stl"/></asset></mujoco>') is None
    for n in range(model_cache.MAX_MODELS + 1):
        (tmp_path / f"old{n}.mjb").write_bytes(b"")
        os.utime(tmp_path / f"old{n}.mjb", (n, n))
    model_cache._prune(tmp_path)
    assert sorted(p.name for p in tmp_path.glob("old*")) == [f"old{n}" + ".mjb" for n in range(2, 9)]


def test_a_dropped_env_leaves_another_envs_frames_alone(env_factory):
    """robosuite frees a render context's GL objects in whatever GL context is current when its Python object
    dies (``guard_render_context_finalizer``): an env dropped without ``close()`` must neither change a live
    env's frames (unguarded, they changed by 90-115/255 on average) nor leave the live env's context not
    current (a collection can come in the middle of its render)."""
    import gc

    live = env_factory("turn_on_the_stove")
    live.reset(0, 0)
    before = live.render()["agentview"]
    dropped = make_env("libero_goal", "put_the_bowl_on_the_plate", ("agentview",), 64, 64)
    dropped.reset(0, 0)
    dropped.render()
    live._make_current()
    del dropped
    gc.collect()
    raw = live.sim.render(camera_name="agentview", width=64, height=64)[::-1, ::-1]  # no make_current here
    assert np.array_equal(raw, before)
    assert np.array_equal(live.render()["agentview"], before)


def test_tasks_with_initial_state_samplers_keep_the_rebuild():
    """A task whose initial state opens a drawer draws from LIBERO's property samplers, a list each rebuild
    appends to: its env keeps LIBERO's rebuild at every reset (see the module docstring)."""
    from vlaprobe.sim import list_tasks

    task = next(t for t in list_tasks("libero_spatial") if "top_drawer" in t)
    env = make_env("libero_spatial", task, cameras=(), max_steps=5)
    for i in (0, 1):
        env.reset(i, 3)
        assert env.raw.object_property_initializers and env.raw.hard_reset is True
    env.close()


def test_reset_is_reproducible_and_uses_the_official_state(env_factory):
    env = env_factory("put_the_bowl_on_the_stove")
    a = env.reset(5, 123)
    sa = env.sim_state()
    b = env.reset(5, 123)
    assert np.array_equal(sa, env.sim_state())
    assert np.array_equal(a["images"]["agentview"], b["images"]["agentview"])
    c = env.reset(6, 123)
    assert not np.array_equal(a["object_state"], c["object_state"])  # another official initial state


def test_stale_timing_reads_robosuites_sample_and_keeps_the_physics(env_factory):
    """``stale`` observations are robosuite's own: its end-effector observable (the value robosuite's step
    returns) equals our state's position exactly; the physics (and so every later step) is that of ``fresh``
    timing; a snapshot restores the stale observation and its sampling phase exactly. (The vla environment
    compares whole episodes, images included, with LeRobot's own LIBERO env.)"""
    env = env_factory("put_the_bowl_on_the_stove")
    a = np.array([0.6, -0.4, 0.3, 0.0, 0.2, 0.1, -1.0])
    runs = {}
    try:
        for timing in ("stale", "fresh"):
            env.observation_timing = timing
            obs = env.reset(1, 5)
            for _ in range(8):
                obs, *_ = env.step(a)
            eef = env._eef_observable()
            runs[timing] = (env.sim_state(), obs, np.array(eef.obs) if eef.is_enabled() else None)
            if timing == "stale":
                snap = env.snapshot()
                later = [env.step(-a)[0] for _ in range(3)]
                back = env.restore(snap)
                again = [env.step(-a)[0] for _ in range(3)]
                assert np.array_equal(back["state"], obs["state"])
                assert np.array_equal(back["images"]["agentview"], obs["images"]["agentview"])
                for x, y in zip(later, again):
                    assert np.array_equal(x["state"], y["state"])
                    assert np.array_equal(x["images"]["agentview"], y["images"]["agentview"])
    finally:
        env.observation_timing = "fresh"
    (s_state, stale, eef), (f_state, fresh, _) = runs["stale"], runs["fresh"]
    assert np.array_equal(s_state, f_state)  # the same physics
    assert np.array_equal(stale["eef_pos"], eef)  # robosuite's own reading
    lag = np.abs(stale["eef_pos"] - fresh["eef_pos"]).max()
    assert 1e-5 < lag < 5e-3  # a few substeps of motion
    assert not np.array_equal(stale["images"]["agentview"], fresh["images"]["agentview"])


def _mjdata_arrays(env, data=None) -> dict[str, np.ndarray]:
    """Every array of the env's MjData (or of ``data``, a copy of it), its integration state and counters,
    but its timers and the index arrays of matrices MuJoCo did not compute in sparse form (arena memory left
    as it was, not results): ``efc_AR``'s where the solver computes no ``efc_AR`` (Newton), ``efc_J``'s
    where the Jacobian is dense."""
    import mujoco

    m, d = env.sim.model._model, env.sim.data._data if data is None else data
    skip = {"timer"} | ({"efc_AR_rowadr", "efc_AR_rownnz"} if d.efc_AR.size == 0 else set())
    if not mujoco.mj_isSparse(m):
        skip |= {"efc_J_colind", "efc_J_rowadr", "efc_J_rownnz", "efc_J_rowsuper"}
    spec = mujoco.mjtState.mjSTATE_INTEGRATION  # the full integration state (warm-start, controls, ...)
    out = {
        "state": np.empty(mujoco.mj_stateSize(m, spec)),
        "scalars": np.array([d.time, d.ncon, d.nefc, d.ne, d.nf, d.nl, d.nisland], dtype=np.float64),
    }
    mujoco.mj_getState(m, d, out["state"], spec)
    for name in dir(d):
        value = getattr(d, name) if not name.startswith("_") and name not in skip else None
        if isinstance(value, np.ndarray):
            out[name] = value.copy()
    return out


def _same_attrs(a, b) -> bool:
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same_attrs(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same_attrs(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):  # the layout too: robosuite's compiled kernels specialise on it
        return (
            isinstance(b, np.ndarray)
            and (a.dtype, a.strides, a.flags.c_contiguous) == (b.dtype, b.strides, b.flags.c_contiguous)
            and bool(np.array_equal(a, b))
        )
    return a == b and type(a) is type(b)


@pytest.mark.parametrize("timing", ["fresh", "stale"])  # stale: no forward pass between control steps
def test_control_step_is_robosuites_step_bit_for_bit(env_factory, monkeypatch, timing):
    """Each substep's forward pass computed once (``sim/control_step.py``) is robosuite's own ``env.step``
    exactly: every MjData array and its integration state, the episode clock, and the controller's, gripper's
    and robot buffers' state (values and array layouts) agree after each of 120 steps of the expert
    grasping, lifting and carrying the bowl (the fingers on it, the gripper closing), against a twin env that runs
    robosuite's step from its reset on (the fallback for envs ``supports`` refuses). Midway a joint velocity is
    written from outside, which the next step's forward pass must see (a step skips it only where the env's
    own pass after the last step computed it for the same integration state). Fresh timing runs the 24
    goal-free substeps of a step as one compiled loop (``ArmSubstep.run``); stale timing samples an
    observable between substeps, so it calls them one at a time (``ArmSubstep.__call__``): both are checked."""
    from vlaprobe.sim import libero_env
    from vlaprobe.sim.control_step import ArmSubstep, mujoco_c_functions, supports

    task = "put_the_bowl_on_the_stove"
    ours, theirs = env_factory(task, cameras=()), env_factory(task, cameras=(), max_steps=299)  # a twin
    assert supports(ours.raw) and mujoco_c_functions() is not None
    ours.observation_timing = theirs.observation_timing = timing
    calls = {"run": 0, "call": 0}
    run, call = ArmSubstep.run, ArmSubstep.__call__

    def counted_run(self, *args):
        calls["run"] += 1
        return run(self, *args)

    def counted_call(self, *args):
        calls["call"] += 1
        return call(self, *args)

    try:
        with monkeypatch.context() as patch:  # the twin resets (and so steps) through robosuite's own step
            patch.setattr(libero_env, "supports", lambda raw: False)
            theirs.reset(2, seeds.env_seed(9))
        assert theirs._arms is None
        monkeypatch.setattr(ArmSubstep, "run", counted_run)
        monkeypatch.setattr(ArmSubstep, "__call__", counted_call)
        _compare_with_robosuite(ours, theirs, task)
        steps = ours.settle_steps + 120  # the reset's settling steps, then the episode's
        assert calls == ({"run": steps, "call": 0} if timing == "fresh" else {"run": 0, "call": steps * 24})
    finally:
        ours.observation_timing = theirs.observation_timing = "fresh"
        theirs.reset(0, 0)  # back on control_step, should another test take this twin


def test_control_step_refuses_arms_it_does_not_compute(env_factory, monkeypatch):
    """``ArmSubstep`` slices the arm's dofs and formats a Panda gripper's action itself: an arm whose dofs are
    not one run, another gripper class, or robosuite with its numba kernels off goes through robosuite's step
    instead."""
    from robosuite import macros
    from robosuite.models.grippers.panda_gripper import PandaGripper

    from vlaprobe.sim.control_step import supports

    env = env_factory("put_the_bowl_on_the_stove", cameras=())
    robot = env.raw.robots[0]
    assert supports(env.raw)
    with monkeypatch.context() as patch:
        patch.setattr(robot.controller, "qvel_index", [0, 1, 2, 3, 4, 5, 7])
        assert not supports(env.raw)
    with monkeypatch.context() as patch:
        patch.setattr(robot.gripper, "__class__", type("OtherGripper", (PandaGripper,), {}))
        assert not supports(env.raw)
    with (
        monkeypatch.context() as patch
    ):  # osc_law calls robosuite's numba kernels: plain Python ones it cannot
        patch.setattr(macros, "ENABLE_NUMBA", False)
        assert not supports(env.raw)
    assert supports(env.raw)


def _finger_touches(env, name: str) -> bool:
    """Whether a gripper finger is in contact with a body whose name contains ``name``."""
    import mujoco

    m, d = env.sim.model._model, env.sim.data._data

    def body(geom) -> str:
        return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[geom])) or ""

    pairs = [(body(g1), body(g2)) for g1, g2 in zip(d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon])]
    return any(("finger" in a and name in b) or ("finger" in b and name in a) for a, b in pairs)


def _compare_with_robosuite(ours, theirs, task):
    from vlaprobe.policies import EpisodeContext, ScriptedExpert
    from vlaprobe.sim.snapshot import capture_attrs

    expert = ScriptedExpert(task)
    obs = ours.reset(2, seeds.env_seed(9))
    expert.reset(EpisodeContext("libero_goal", task, ours.instruction, 2, 9, ours))
    assert _same_attrs(_mjdata_arrays(ours), _mjdata_arrays(theirs))
    contacts, gripper = 0, set()  # steps with a finger on the bowl; gripper commands seen
    for t in range(120):
        if t % 5 == 0:
            chunk = expert.greedy_chunk(obs)
        a = np.clip(np.asarray(chunk[t % 5], dtype=np.float64), -1.0, 1.0)
        if t == 60:  # a write from outside between two steps: the next step must run its own forward pass
            for env in (ours, theirs):
                env.sim.data.qvel[0] += 1e-3
        obs, reward, ok, _ = ours.step(a, render=False)
        _, their_reward, their_ok, _ = theirs.step(a, render=False)
        assert (reward, ok) == (their_reward, their_ok), t
        for mine, ref in [
            (ours.sim.data._data, theirs.sim.data._data),
            (ours._sampled_data, theirs._sampled_data),
        ]:  # stale: the data robosuite sampled
            if mine is None:
                continue
            mine, ref = _mjdata_arrays(ours, mine), _mjdata_arrays(theirs, ref)
            differ = sorted(k for k in mine if not np.array_equal(mine[k], ref[k], equal_nan=True))
            assert not differ, f"step {t}: {differ}"
        assert (ours.raw.timestep, ours.raw.cur_time) == (theirs.raw.timestep, theirs.raw.cur_time)
        for x, y in zip(ours._python_objects(), theirs._python_objects()):
            mine, ref = capture_attrs(x), capture_attrs(y)
            for attrs in (mine, ref):  # LIBERO appends to it at every reset: it counts the env's resets
                attrs.pop("visualization_sites_list", None)
            assert _same_attrs(mine, ref), (t, type(x).__name__)
        contacts += _finger_touches(ours, "bowl")
        gripper.add(float(np.sign(a[-1])))
    assert contacts > 0 and gripper == {-1.0, 1.0}  # the grasp happened: the comparison saw it


def test_image_convention_is_the_rotated_render(env_factory):
    """The policy image is MuJoCo's bottom-up buffer rotated 180 degrees (openpi/LeRobot)."""
    env = env_factory("put_the_bowl_on_the_stove")
    obs = env.reset(0, 0)
    raw = env.sim.render(camera_name="agentview", width=64, height=64)
    assert np.array_equal(obs["images"]["agentview"], raw[::-1, ::-1])
    # upright: the table (bright, wooden) fills the bottom rows, the dark background the top rows
    img = obs["images"]["agentview"].astype(float)
    assert img[-16:].mean() > img[:8].mean()


def test_render_state_rerenders_a_stored_frame(env_factory):
    env = env_factory("put_the_bowl_on_the_stove")
    obs = env.reset(0, 0)
    state = env.sim_state()
    for _ in range(5):
        env.step(np.array([1.0, 0, 0, 0, 0, 0, -1]), render=False)
    live = env.sim_state()
    images = env.render_state(state)
    assert np.array_equal(images["agentview"], obs["images"]["agentview"])
    assert np.array_equal(env.sim_state(), live)  # the live episode is untouched


def test_unknown_camera_is_refused(env_factory):
    with pytest.raises(ValueError, match="unknown camera"):
        make_env("libero_goal", "turn_on_the_stove", cameras=("nosuchcam",))
    # the names config validation checks against are the scene's own (all but libero_10's paperview)
    from vlaprobe.sim import SCENE_CAMERAS

    scene = {n for n in env_factory("turn_on_the_stove", cameras=()).sim.model.camera_names if n}
    assert scene == set(SCENE_CAMERAS) - {"paperview"}


def test_unavailable_render_backend_fails_clearly(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(RenderBackendError, match="glfw needs a display"):
        check_backend("glfw")
    with pytest.raises(RenderBackendError, match="valid backends"):
        check_backend("vulkan")
    check_backend("egl")  # the default works headless here
