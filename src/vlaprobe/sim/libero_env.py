"""A LIBERO task as an episode-level environment with exact snapshots and explicit rendering.

Built once per task and reused across episodes. Episodes start the way openpi and LeRobot start them:
``env.seed(seed)``, ``env.reset()`` THEN ``env.set_init_state(official_state)`` (the reverse order loses the
initial state), then ``settle_steps`` no-op steps with the gripper open; step ``t = 0`` is the first
observation after settling, and an episode may take at most ``max_steps`` steps (LIBERO-Goal: 300).
LIBERO's reset rebuilds the simulator from its XML every episode (about 2 s); with ``soft_reset`` (the
default) none does: each resets the simulator the constructor built, in place, after putting back the
Python-side state and model colours the construction left, which a rebuild would have made anew (the
gripper's accumulated action among them): the episodes are bit-identical to rebuilt ones (tested).
A task whose initial state opens, closes or switches something (LIBERO's object property samplers: none in
LIBERO-Goal, some in LIBERO-Spatial, -10 and -90) keeps LIBERO's rebuild: each rebuild appends its samplers
to a list that every reset then draws from, so there the draws before the fixtures are placed, and so the
scene, depend on how many resets the env has had, which no reset in place can reproduce.

Images follow the convention of openpi and LeRobot's LIBERO integration: MuJoCo renders bottom-up
(OpenGL), and the policy sees that buffer rotated by 180 degrees (``raw[::-1, ::-1]``), i.e. upright and
mirrored left-right. Only the configured cameras are rendered, and only when asked: robosuite's own
observables are disabled, so physics-only steps (simulator branches) cost no rendering at all.
``observation_timing`` (see ``_forward``): ``fresh`` computes observations from the state after each step,
so ``sim_state()`` re-renders a frame exactly; ``stale`` reads them where robosuite's observables sample
them, as LeRobot and openpi see them: inside the step's substep loop, a few 2 ms substeps old (the physics,
and so the episode's future, is the same in both).
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .. import seeds
from .control_step import arm_substeps, control_step, supports
from .model_cache import cached_models
from .render import (
    apply_render_quality,
    check_render_quality,
    guard_render_context_finalizer,
    make_current,
    render_quality_at_build,
)
from .snapshot import Snapshot, capture_attrs, restore_attrs
from .tasks import TaskSpec, get_task, init_states

NOOP_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)
ACTION_DIM = 7
OBSERVATION_TIMINGS = ("fresh", "stale")  # see LiberoEnv._forward


GOAL_PREFIX = "goal/"  # object_state entries that carry the task's goal in roles (LiberoEnv._goal_roles)
GOAL_ENTRIES = [f"{GOAL_PREFIX}{r}/{c}" for r in ("carried", "target") for c in "xyz"] + [
    f"{GOAL_PREFIX}joint"
]


class EpisodeOverError(RuntimeError):
    """Stepping past the episode cap, or before the first reset."""


def quat_xyzw_to_axisangle(q: np.ndarray) -> np.ndarray:
    """Axis-angle (3,) of an xyzw quaternion, as robosuite, openpi and LeRobot compute the LIBERO state."""
    q = np.asarray(q, dtype=np.float64)
    w = float(np.clip(q[3], -1.0, 1.0))
    den = np.sqrt(1.0 - w * w)
    if den < 1e-10:
        return np.zeros(3)
    return q[:3] * 2.0 * np.arccos(w) / den


class SceneView:
    """Privileged, read-only access to the live scene by MuJoCo name (for scripted experts and oracles)."""

    def __init__(self, env: LiberoEnv):
        self._env = env

    @property
    def _sim(self):
        return self._env.sim

    def _id(self, kind: str, name: str) -> int:
        m = self._sim.model
        try:
            return getattr(m, f"{kind}_name2id")(name)
        except Exception as exc:  # robosuite raises ValueError with an unhelpful message
            names = getattr(m, f"{kind}_names")
            near = [n for n in names if n and name.split("_")[0] in n][:12]
            raise KeyError(f"no {kind} named {name!r} in this scene; similar: {near}") from exc

    def body_pos(self, name: str) -> np.ndarray:
        return self._sim.data.body_xpos[self._id("body", name)].copy()

    def body_mat(self, name: str) -> np.ndarray:
        return self._sim.data.body_xmat[self._id("body", name)].reshape(3, 3).copy()

    def site_pos(self, name: str) -> np.ndarray:
        return self._sim.data.site_xpos[self._id("site", name)].copy()

    def site_mat(self, name: str) -> np.ndarray:
        return self._sim.data.site_xmat[self._id("site", name)].reshape(3, 3).copy()

    def geom_pos(self, name: str) -> np.ndarray:
        return self._sim.data.geom_xpos[self._id("geom", name)].copy()

    def joint_qpos(self, name: str) -> float:
        m = self._sim.model
        return float(self._sim.data.qpos[m.jnt_qposadr[self._id("joint", name)]])


class LiberoEnv:
    """One LIBERO task; see the module docstring for the episode, image and snapshot conventions."""

    def __init__(
        self,
        spec: TaskSpec,
        cameras: Sequence[str] = ("agentview",),
        height: int = 128,
        width: int = 128,
        max_steps: int | None = None,
        settle_steps: int = 10,
        render_quality: str = "libero",
        observation_timing: str = "fresh",
        soft_reset: bool = True,
    ):
        from libero.libero.envs.env_wrapper import ControlEnv, OffScreenRenderEnv

        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        self.spec = spec
        self.cameras = tuple(cameras)
        self.height, self.width = int(height), int(width)
        self.max_steps = int(max_steps if max_steps is not None else spec.max_steps)
        self.settle_steps = int(settle_steps)
        check_render_quality(render_quality)  # before the (slow) build
        guard_render_context_finalizer()  # a dropped env must not free this one's GL objects
        self.render_quality = render_quality
        if observation_timing not in OBSERVATION_TIMINGS:
            raise ValueError(
                f"observation_timing must be one of {', '.join(OBSERVATION_TIMINGS)}, got "
                f"{observation_timing!r}"
            )
        self.observation_timing = observation_timing
        self.soft_reset = bool(soft_reset)
        self._pristine: tuple[list, np.ndarray, np.ndarray, dict] | None = None  # the built env's _side_state
        kwargs = dict(
            bddl_file_name=spec.bddl_file,
            camera_heights=self.height,
            camera_widths=self.width,
            use_camera_obs=False,  # we render the configured cameras ourselves, only when asked
            ignore_done=True,  # the episode cap is ours; a successful branch never ends the episode
        )
        # the constructor's own build renders at quality, and its model may come compiled from disk
        with render_quality_at_build(self.render_quality), cached_models():
            if self.cameras:
                self._env = OffScreenRenderEnv(camera_names=list(self.cameras), **kwargs)
            else:
                self._env = ControlEnv(has_offscreen_renderer=False, **kwargs)
        self._init_states = init_states(spec.suite, spec.name)
        for observable in self.raw._observables.values():
            observable.set_enabled(False)
        self.scene = SceneView(self)
        self._t = -1
        self.last_render_s = 0.0
        self._last_action: np.ndarray | None = None
        self._history = b""  # seeds.history_key chain of the actions executed since reset
        self._token = 0
        self._success = False
        self._sampler: Any = None  # stale timing: robosuite's observable whose sampling we follow
        self._sampled_data: Any = None  # ... and the MjData copied when it sampled
        self._arms: list | None = None  # control_step's per-robot substeps, built at each reset
        self._forwarded: np.ndarray | None = None  # the integration state ``_forward`` last computed, if any
        self._validate_cameras()
        self._index_scene()
        apply_render_quality(self.raw, self.render_quality)
        if self.soft_reset and not self.raw.object_property_initializers:
            # robosuite resets the constructor's MjSim in place from the first reset on, each from the state
            # the construction left (nothing of an episode in it): no reset rebuilds the simulator
            self.raw.hard_reset = False
            self._pristine = self._side_state()

    # ------------------------------------------------------------------ handles
    @property
    def raw(self):
        """The LIBERO/robosuite environment underneath (``ControlEnv.env``)."""
        return self._env.env

    @property
    def sim(self):
        """The live MjSim; a reset may rebuild it (every one without ``soft_reset``, or of a task with
        property samplers), so never keep it across episodes."""
        return self._env.env.sim

    @property
    def instruction(self) -> str:
        return self.spec.instruction

    @property
    def t(self) -> int:
        return self._t

    @property
    def episode_token(self) -> int:
        """Changes with every reset: snapshots and followers of one episode carry it."""
        return self._token

    @property
    def n_init_states(self) -> int:
        return len(self._init_states)

    def _validate_cameras(self) -> None:
        names = set(self.sim.model.camera_names)
        bad = [c for c in self.cameras if c not in names]
        if bad:
            raise ValueError(f"unknown camera(s) {bad}; this scene has: {sorted(n for n in names if n)}")

    # ------------------------------------------------------------------ episode
    def reset(self, init_index: int, seed: int) -> dict[str, Any]:
        """Start an episode from official initial state ``init_index``; returns the observation at t=0."""
        if not 0 <= init_index < len(self._init_states):
            raise ValueError(
                f"init_index {init_index} out of range: {self.spec.name} has {len(self._init_states)} "
                f"initial states (0..{len(self._init_states) - 1})"
            )
        self._env.seed(int(seed) % (2**32))
        self._forwarded = None
        self._make_current()  # a hard reset frees this env's render context: free it in its own GL context
        # stale timing samples with robosuite's eef observable: enabled before the reset, whose forced update
        # starts its timer as in robosuite's own envs (all observables on, as LeRobot's env has them)
        self._eef_observable().set_enabled(self.observation_timing == "stale")
        if self._pristine is not None:  # a soft reset: start from what the construction left
            self._put_side_state(*self._pristine)
        with cached_models():  # a hard reset compiles the scene again
            self._env.reset()
        apply_render_quality(self.raw, self.render_quality)  # a hard reset rebuilt the simulator and context
        self._hook_sampling()  # ... and robosuite's observables
        self._arms = arm_substeps(self.raw) if supports(self.raw) else None  # ... and perhaps the robots
        self._env.set_init_state(self._init_states[init_index])
        for _ in range(self.settle_steps):
            self._control(NOOP_ACTION)
        self._forward()
        self._index_scene()
        self._t = 0
        self._token += 1
        self.episode_start = (int(init_index), int(seed))  # what reset() was given: another env can follow
        self._last_action = None
        self._history = b""
        self._success = bool(self.raw._check_success())
        return self.observe(render=True)

    def step(self, action: np.ndarray, render: bool = True) -> tuple[dict[str, Any], float, bool, dict]:
        """Apply one 7-d action in [-1, 1]; returns (obs, reward, success, info). Success never ends it."""
        if self._t < 0:
            raise EpisodeOverError("step() before reset()")
        if self._t >= self.max_steps:
            raise EpisodeOverError(f"episode cap reached: {self.max_steps} steps")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 7 finite numbers, got {np.asarray(action).tolist()}")
        t0 = time.perf_counter()
        reward, done = self._control(np.clip(a, -1.0, 1.0))
        self._forward()
        step_s = time.perf_counter() - t0
        self._t += 1
        self._last_action = a
        self._history = seeds.history_key(self._history, a)
        self._success = bool(done)
        obs = self.observe(render=render)
        info = {"step_s": step_s, "render_s": self.last_render_s}
        return obs, float(reward), self._success, info

    def _control(self, action: np.ndarray) -> tuple[float, bool]:
        """One control step of the raw env: ``control_step`` (robosuite's physics and controller bit for bit,
        without their repeated forward passes and lookups) where it supports the robot, robosuite's step
        otherwise."""
        forwarded = self._forwarded is not None and np.array_equal(self._forwarded, self._integration_state())
        self._forwarded = None
        if self._arms is not None:
            return control_step(self.raw, action, self._arms, forwarded=forwarded)
        _, reward, done, _ = self._env.step(action)
        return float(reward), bool(done)

    def run_prefix(self, actions) -> tuple[dict[str, Any], float, bool, bool]:
        """Execute an action prefix without rendering until success or the episode cap: (last observation,
        summed reward, success, ended). The one loop that greedy steps, candidate branches, rollouts' callers
        and calibration share."""
        if len(actions) == 0:
            raise ValueError("an action prefix needs at least one action")
        total = 0.0
        for action in actions:
            obs, reward, ok, _ = self.step(action, render=False)
            total += reward
            if ok or self._t >= self.max_steps:
                return obs, total, bool(ok), True
        return obs, total, False, False

    @property
    def success(self) -> bool:
        """LIBERO's success predicate at the current state."""
        return self._success

    # ------------------------------------------------------------------ observation
    def _forward(self) -> None:
        """Recompute derived quantities for the state the step produced (``fresh`` timing only).

        After ``mj_step`` MuJoCo's positions still describe the state before the last 2 ms substep. With
        ``fresh`` timing observations and images are computed after ``mj_forward``, exactly those of
        ``sim_state()``; ``stale`` timing reads the data robosuite's observables sampled (``_hook_sampling``).
        The future is the same either way: the policy substep of every control step starts with a forward
        pass of its own anyway (``control_step``; robosuite's step runs one before every substep), and
        ``forward`` does not touch the warm-start. So the next step skips its own where this one ran and the
        integration state is still the one it computed from (``_forwarded``, compared in full: a write to the
        MjData from outside, a restore or a reset makes the next step run its own): a forward pass of the same
        state, controls and warm-start computes the same values again, and writes none of them.
        """
        if self.observation_timing == "stale":
            return
        import mujoco

        mujoco.mj_forward(self.sim.model._model, self.sim.data._data)
        self._forwarded = self._integration_state()

    def _integration_state(self) -> np.ndarray:
        """Everything a forward pass reads (``mjSTATE_INTEGRATION``: time, positions, velocities, actuator
        states, warm-start, controls, applied forces, mocap, equality flags, user data)."""
        import mujoco

        m, d = self.sim.model._model, self.sim.data._data
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        out = np.empty(mujoco.mj_stateSize(m, spec), dtype=np.float64)
        mujoco.mj_getState(m, d, out, spec)
        return out

    def _hook_sampling(self) -> None:
        """``stale`` timing: keep a copy of the simulator data at the moment robosuite samples its observables.

        robosuite samples every observable at the first substep after its timer wraps (at 20 Hz control and
        500 Hz physics: after the 24th of 25 substeps, where body positions are those after the 23rd; where
        the timer's float sums put it, so it is followed, not assumed). Its end-effector position sensor
        stands for all of them (one rate, one timer phase): its sensor call copies the data (about 0.7 ms a
        step), and its timer is part of every snapshot. A hard reset gives the observables new sensors, so
        this runs after every reset (the observable is enabled before it, see ``reset``)."""
        self._sampler, self._sampled_data = None, None
        if self.observation_timing != "stale":
            return
        sampler = self._eef_observable()
        sensor = getattr(sampler._sensor, "unhooked", sampler._sensor)  # never a hook around a hook

        def sample(cache):
            self._sampled_data = copy.copy(self.sim.data._data)
            return sensor(cache)

        sample.__modality__ = sensor.__modality__  # robosuite groups observations by their sensor's modality
        sample.unhooked = sensor
        sampler._sensor = sample
        self._sampler = sampler

    def _eef_observable(self):
        return self.raw._observables[f"{self.raw.robots[0].robot_model.naming_prefix}eef_pos"]

    def _observed_data(self):
        """The MjData the current observation is read from: the live data, or robosuite's sample (``stale``)."""
        if self.observation_timing != "stale":
            return self.sim.data._data
        if self._sampled_data is None:
            raise EpisodeOverError("stale timing: robosuite has sampled no observation yet (reset() first)")
        return self._sampled_data

    def _index_scene(self) -> None:
        sim = self.sim
        m = sim.model
        robot = self.raw.robots[0]
        self._eef_site = robot.eef_site_id
        self._eef_body = m.body_name2id(robot.robot_model.eef_name)
        self._gripper_q = np.asarray(robot._ref_gripper_joint_pos_indexes)
        self._arm_q = np.asarray(robot._ref_joint_pos_indexes)
        bodies, joints, names = [], [], []
        for name, obj in self.raw.objects_dict.items():
            bodies.append(m.body_name2id(obj.root_body))
            names += [f"{name}/{k}" for k in ("x", "y", "z", "qx", "qy", "qz", "qw")]
        for name, obj in self.raw.fixtures_dict.items():
            for j in getattr(obj, "joints", []):
                jid = m.joint_name2id(j)
                if m.jnt_type[jid] in (2, 3):  # slide, hinge: articulated fixtures (drawers, knobs)
                    joints.append(m.jnt_qposadr[jid])
                    names.append(f"{name}/{j}")
        self._obj_bodies = np.asarray(bodies, dtype=int)
        self._fixture_q = np.asarray(joints, dtype=int)
        self._goal = self._goal_roles()
        self.object_state_names = names + GOAL_ENTRIES

    def _goal_roles(self) -> tuple[int | None, tuple[str, int], int | None]:
        """The task's goal in roles, from its BDDL goal predicates: the body that must be carried (the first
        argument of the first ``on``/``in`` predicate on a movable object; None when the goal is articulated,
        then the gripper stands in), the target it must reach (a region site, or an object's or fixture's body),
        and the qpos address of the goal's articulated joint (a region's or a fixture's first joint), if any."""
        m, raw = self.sim.model, self.raw
        preds = [p for p in raw.parsed_problem["goal_state"] if len(p) >= 2]
        if not preds:
            raise ValueError(f"{self.spec.name}: the BDDL file has no goal predicate")
        carried, target = None, preds[0][1]
        for p in preds:
            if len(p) >= 3 and p[1] in raw.objects_dict:
                carried, target = m.body_name2id(raw.objects_dict[p[1]].root_body), p[2]
                break

        def point(name: str) -> tuple[str, int]:
            if name in raw.objects_dict or name in raw.fixtures_dict:
                return "body", m.body_name2id((raw.objects_dict | raw.fixtures_dict)[name].root_body)
            return "site", m.site_name2id(name)

        joint = None
        for name in (a for p in preds for a in p[1:]):
            owner = raw.object_sites_dict.get(name) or raw.fixtures_dict.get(name)
            if owner is not None and getattr(owner, "joints", None):
                joint = m.jnt_qposadr[m.joint_name2id(owner.joints[0])]
                break
        return carried, point(target), joint

    def _make_current(self) -> None:
        """Make this env's GL context current. robosuite renders into, and frees render contexts in, whatever
        context is current; with several envs in one process, another env's reset would otherwise free this
        env's GL objects (same ids) or render into another env's buffers."""
        ctx = getattr(self.sim, "_render_context_offscreen", None)
        if ctx is not None:
            make_current(ctx.gl_ctx)

    def render(self) -> dict[str, np.ndarray]:
        """Render the configured cameras of the current observation, in the policy's image convention (see
        module docstring)."""
        return self._render(self._observed_data())

    def _render(self, data) -> dict[str, np.ndarray]:
        """Render the scene of ``data`` (an MjData of this model); the live data is put back afterwards."""
        self._make_current()
        live = self.sim.data._data
        self.sim.data._data = data
        try:
            return {
                cam: np.ascontiguousarray(
                    self.sim.render(camera_name=cam, width=self.width, height=self.height)[::-1, ::-1]
                )
                for cam in self.cameras
            }
        finally:
            self.sim.data._data = live

    def observe(self, render: bool = True) -> dict[str, Any]:
        """The observation at the current step (images only if ``render``)."""
        import mujoco

        d = self._observed_data()
        eef_pos = d.site_xpos[self._eef_site].copy()
        wxyz = d.xquat[self._eef_body]
        eef_quat = np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])
        gripper_qpos = d.qpos[self._gripper_q].copy()
        joint_pos = d.qpos[self._arm_q].copy()
        twist = np.empty(6)
        mujoco.mj_objectVelocity(self.sim.model._model, d, mujoco.mjtObj.mjOBJ_SITE, self._eef_site, twist, 0)
        eef_vel = np.concatenate([twist[3:], twist[:3]])  # (linear, angular), world frame, per second
        state = np.concatenate([eef_pos, quat_xyzw_to_axisangle(eef_quat), gripper_qpos]).astype(np.float32)
        quats = d.xquat[self._obj_bodies][:, [1, 2, 3, 0]]
        carried, (kind, target), joint = self._goal
        goal = [
            eef_pos if carried is None else d.xpos[carried],
            (d.xpos if kind == "body" else d.site_xpos)[target],
            [0.0 if joint is None else d.qpos[joint]],
        ]
        object_state = np.concatenate(
            [
                np.concatenate([d.xpos[self._obj_bodies], quats], axis=1).reshape(-1),
                d.qpos[self._fixture_q],
                *goal,
            ]
        ).astype(np.float32)
        t0 = time.perf_counter()
        images = self.render() if render else {}
        self.last_render_s = time.perf_counter() - t0  # seconds the last observe() spent rendering
        return {
            "t": self._t,
            "instruction": self.spec.instruction,
            "images": images,
            "state": state,  # 8-d: eef pos, eef axis-angle, 2 gripper joints (openpi/LeRobot LIBERO state)
            "proprio": np.concatenate([state, joint_pos.astype(np.float32)]),
            "eef_pos": eef_pos,
            "eef_quat": eef_quat,
            "eef_vel": eef_vel,
            "gripper_qpos": gripper_qpos,
            "object_state": object_state,
            "success": self._success,
            "last_action": None if self._last_action is None else self._last_action.copy(),
            "action_history": self._history,  # identifies every action since reset (seeds.history_key)
        }

    # ------------------------------------------------------------------ state
    def sim_state(self) -> np.ndarray:
        """MuJoCo's physics state (float64: time, qpos, qvel, act, plugin state) of the current step.

        Enough to re-render the frame (``render_state``; under ``stale`` timing that render is one substep
        newer than the observed frame) or to restart physics from it; an exact
        continuation of the episode needs a :meth:`snapshot` (warm-starts and controller state too).
        """
        import mujoco

        m, d = self.sim.model._model, self.sim.data._data
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        out = np.empty(mujoco.mj_stateSize(m, spec), dtype=np.float64)
        mujoco.mj_getState(m, d, out, spec)
        return out

    def render_state(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Re-render a stored ``sim_state`` of this episode's scene, leaving the live episode untouched."""
        import mujoco

        snap = self.snapshot()
        m, d = self.sim.model._model, self.sim.data._data
        mujoco.mj_setState(m, d, np.asarray(state, dtype=np.float64), mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(m, d)
        self.raw._post_process()  # object flags and the colours that depend on them (stove burner)
        images = self._render(d)
        self.restore(snap, render=False)
        return images

    def _side_state(self) -> tuple[list, np.ndarray, np.ndarray, dict]:
        """An episode's state beside the MjData: the plain attributes of the Python objects of
        ``_python_objects``, the model colours and the objects' and fixtures' flags (``object_properties``)."""
        m = self.sim.model._model
        props = {
            name: copy.deepcopy(obj.object_properties)
            for name, obj in self._scene_objects().items()
            if hasattr(obj, "object_properties")
        }
        return (
            [(o, capture_attrs(o)) for o in self._python_objects()],
            m.site_rgba.copy(),
            m.geom_rgba.copy(),
            props,
        )

    def _put_side_state(
        self, objects: list, site_rgba: np.ndarray, geom_rgba: np.ndarray, props: dict
    ) -> None:
        m = self.sim.model._model
        for obj, state in objects:
            restore_attrs(obj, state)
        m.site_rgba[:] = site_rgba
        m.geom_rgba[:] = geom_rgba
        everything = self._scene_objects()
        for name, p in props.items():
            everything[name].object_properties = copy.deepcopy(p)

    def _scene_objects(self) -> dict[str, Any]:
        """LIBERO's movable objects and fixtures by name (the holders of ``object_properties``)."""
        return {**self.raw.objects_dict, **self.raw.fixtures_dict}

    def _python_objects(self) -> list[Any]:
        from robosuite.utils.buffers import Buffer

        objs: list[Any] = [self.raw]
        for robot in self.raw.robots:
            objs += [robot, robot.controller, robot.gripper]
            objs += [v for v in vars(robot).values() if isinstance(v, Buffer)]
        if self._sampler is not None:  # stale timing: the sampling timer decides which substep is observed
            objs.append(self._sampler)
        return objs

    def snapshot(self) -> Snapshot:
        """Capture the complete episode state (physics, model colours, clocks, controller, object flags)."""
        if self._t < 0:
            raise EpisodeOverError("snapshot() before reset()")
        data = copy.copy(self.sim.data._data)  # MjData.__copy__ is mj_copyData: every array, derived included
        objects, site_rgba, geom_rgba, props = self._side_state()
        return Snapshot(
            episode_token=self._token,
            t=self._t,
            data=data,
            site_rgba=site_rgba,
            geom_rgba=geom_rgba,
            python_state=objects,
            wrapper_state={
                "success": self._success,
                "last_action": self._last_action,
                "history": self._history,
                "object_properties": props,
                "sampled_data": None if self._sampler is None else copy.copy(self._sampled_data),
            },
        )

    def restore(self, snap: Snapshot, render: bool = True) -> dict[str, Any]:
        """Return the episode to ``snap`` exactly; returns the observation there."""
        if snap.episode_token != self._token:
            raise ValueError("snapshot belongs to another episode (each reset() starts a new one)")
        # The Python bindings expose no in-place mj_copyData, so the live MjData is replaced by a fresh copy.
        # robosuite reaches it only through the ``sim.data`` wrapper (render contexts and controllers too),
        # so swapping the wrapper's ``_data`` is seen everywhere.
        self.sim.data._data = copy.copy(snap.data)
        self._forwarded = None  # (its own forward pass perhaps, but of another state than the last)
        self._put_side_state(
            snap.python_state, snap.site_rgba, snap.geom_rgba, snap.wrapper_state["object_properties"]
        )
        self._t = snap.t
        self._success = snap.wrapper_state["success"]
        self._last_action = snap.wrapper_state["last_action"]
        self._history = snap.wrapper_state["history"]
        if self._sampler is not None:
            self._sampled_data = copy.copy(snap.wrapper_state["sampled_data"])
        return self.observe(render=render)

    def close(self) -> None:
        self._make_current()
        self._env.close()


def make_env(
    suite: str,
    task: str,
    cameras: Sequence[str] = ("agentview",),
    height: int = 128,
    width: int = 128,
    max_steps: int | None = None,
    settle_steps: int = 10,
    render_quality: str = "libero",
    observation_timing: str = "fresh",
    soft_reset: bool = True,
) -> LiberoEnv:
    """Build the env of ``task`` in ``suite`` (names as LIBERO spells them, e.g. ``libero_goal``)."""
    return LiberoEnv(
        get_task(suite, task),
        cameras,
        height,
        width,
        max_steps,
        settle_steps,
        render_quality,
        observation_timing,
        soft_reset,
    )
