"""One 50 ms control step of a LIBERO env: robosuite's physics and controller, without their redundancy.

robosuite's ``MujocoEnv.step`` runs three forward passes per 2 ms substep: its own ``sim.forward()``, the
controller's (``Controller.update`` calls it again on the same state), and the one inside ``mj_step``. One
is needed: ``mj_step1`` computes positions and velocities (all the OSC controller and the gripper read:
site poses, Jacobians, the mass matrix, bias forces), the controller sets ``ctrl``, and ``mj_step2``
computes actuation, accelerations and constraints and integrates, the arithmetic ``mj_step`` would do. The
policy substep (the first of a step) keeps robosuite's full forward and its own ``robot.control``: the goal
is set there, and the robot records its force-torque sensor, an acceleration-stage reading. The other 24
substeps run the OSC law through :class:`ArmSubstep`, which does robosuite's arithmetic (its own compiled
kernels, the same products on the same array layouts) without the name lookups, property chains and
copies around it, which were most of a substep once the repeated forward passes were gone; the law itself
is one numba function (``sim/osc_law.py``), not forty-odd numpy calls. Where no observable samples between
substeps (fresh timing), the 24 run as one compiled loop (``ArmSubstep.run``) that calls MuJoCo's C
functions itself, without the Python around each substep. ``benchmarks/control_step.py`` times all three
against robosuite's own step.

The result is the same simulator, bit for bit (``tests/test_sim.py`` compares every ``MjData`` array and
the controller's, gripper's and robot's state with robosuite's own step, under both observation timings).
One difference is left, after a numerical blow-up only: ``mj_step1`` resets a diverged state before the
controller runs where robosuite resets it inside ``mj_step`` after (MuJoCo warns either way). Envs that
``supports`` does not accept go through robosuite's step.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

SUPPORTED_CONTROLLERS = ("OSC_POSE",)  # LIBERO's; it reads positions and velocities only


class _ForwardDone:
    """Make the MjSim's ``forward()`` a no-op while the controller runs: the state it would recompute is
    computed already. An instance attribute shadows the method; whatever was there before (a hook of
    someone else's) is put back afterwards, also on error."""

    _NONE = object()

    def __init__(self, sim: Any):
        self.sim = sim

    def __enter__(self) -> None:
        self.before = vars(self.sim).get("forward", self._NONE)
        self.sim.forward = _no_forward

    def __exit__(self, *exc: object) -> None:
        if self.before is self._NONE:
            del self.sim.forward
        else:
            self.sim.forward = self.before


def _no_forward() -> None:
    return None


def supports(raw: Any) -> bool:
    """Whether ``raw`` (a robosuite env) is one this step reproduces exactly: LIBERO's step, pre-action and
    observable update (not a subclass's own), no viewer, no MuJoCo control callback, an integrator that
    ``mj_step2`` runs as ``mj_step`` does (not RK4), and single-arm robots (not a subclass) with one run of
    arm dofs, a Panda gripper and no zero torque limit (LIBERO's robots: np.clip and the minimum of the
    maximum differ only at signed zeros) under OSC_POSE with position and orientation uncoupled and no
    interpolators (what ``ArmSubstep`` computes; the gains are read at every substep, so any impedance
    mode), with robosuite's numba kernels enabled (``macros.ENABLE_NUMBA``: ``osc_law`` calls them)."""
    import mujoco
    from libero.libero.envs.bddl_base_domain import BDDLBaseDomain
    from robosuite import macros
    from robosuite.controllers.osc import OperationalSpaceController
    from robosuite.environments.base import MujocoEnv
    from robosuite.models.grippers.panda_gripper import PandaGripper
    from robosuite.robots.single_arm import SingleArm

    def arm_ok(robot: Any) -> bool:
        c = getattr(robot, "controller", None)
        return (
            type(robot) is SingleArm
            and robot.has_gripper
            and type(robot.gripper) is PandaGripper
            and type(c) is OperationalSpaceController
            and c.name in SUPPORTED_CONTROLLERS
            and c.uncoupling
            and c.interpolator_pos is None
            and c.interpolator_ori is None
            and _contiguous(c.qvel_index)
            and bool(np.all(np.asarray(robot.torque_limits) != 0))
        )

    kind = type(raw)
    return (
        macros.ENABLE_NUMBA
        and isinstance(raw, BDDLBaseDomain)
        and kind.step is BDDLBaseDomain.step
        and kind._pre_action is BDDLBaseDomain._pre_action
        and kind._update_observables is MujocoEnv._update_observables
        and getattr(raw, "viewer", None) is None
        and mujoco.get_mjcb_control() is None
        and raw.sim.model._model.opt.integrator != mujoco.mjtIntegrator.mjINT_RK4
        and all(arm_ok(r) for r in raw.robots)
    )


def _contiguous(index: Any) -> bool:
    """Whether ``index`` (a list of dof indices) is one increasing run, as a single arm's are."""
    q = np.asarray(index)
    return q.ndim == 1 and len(q) > 0 and bool(np.array_equal(q, np.arange(q[0], q[0] + len(q))))


class ArmSubstep:
    """robosuite's ``SingleArm.control`` for a substep that sets no goal (``policy_step=False``) under
    ``OperationalSpaceController.run_controller``, with everything that does not change within an episode
    looked up once: the site and actuator indices, the torque limits, the gripper's control range. Leaves
    the controller, robot and gripper exactly as robosuite's call would."""

    def __init__(self, robot: Any):
        import mujoco

        from .osc_law import osc_law, osc_substeps  # imports robosuite's kernels; compiled once, then cached

        self._mujoco, self._law, self._substeps = (
            mujoco,
            osc_law,
            osc_substeps,
        )  # resolved once, not every step
        c, model = robot.controller, robot.sim.model
        self.robot, self.controller = robot, c
        self.site = model.site_name2id(c.eef_name)
        self.nv = model.nv
        # integer arrays index as robosuite's lists do (the same copies), without converting a list each time
        self.qpos_index = np.asarray(c.qpos_index, dtype=np.intp)
        self.qvel_index = np.asarray(c.qvel_index, dtype=np.intp)
        # the actuators' control ranges, which robosuite re-reads at every substep, are fixed for an episode
        # (LIBERO randomizes no dynamics); the substeps are built again at every reset
        self.low, self.high = (np.array(x) for x in robot.torque_limits)
        self.arm_actuators = np.asarray(robot._ref_joint_actuator_indexes, dtype=np.intp)
        self.grip_actuators = np.asarray(
            [model.actuator_name2id(a) for a in robot.gripper.actuators], dtype=np.intp
        )
        ctrl_range = model.actuator_ctrlrange[self.grip_actuators]
        self.grip_bias = 0.5 * (ctrl_range[:, 1] + ctrl_range[:, 0])
        self.grip_weight = 0.5 * (ctrl_range[:, 1] - ctrl_range[:, 0])
        # the arm's dofs, contiguous (``supports``), as a slice: a sliced copy is the array robosuite's
        # fancy-indexed one is, at a fraction of the cost
        self.arm = slice(int(self.qvel_index[0]), int(self.qvel_index[0]) + len(self.qvel_index))
        self.jacp, self.jacr = np.zeros((3, self.nv)), np.zeros((3, self.nv))  # mj_jacSite fills them whole
        self.mass = np.zeros((self.nv, self.nv))  # as mj_fullM does the whole matrix
        self.grip_speed, self.grip_step = None, None
        self.control_dim = c.control_dim  # fixed by the controller's impedance mode

    def __call__(self, m: Any, d: Any, action: np.ndarray) -> None:
        mujoco, c, robot = self._mujoco, self.controller, self.robot
        # Controller.update (its forward pass is mj_step1's); one Jacobian call serves the velocities too
        mujoco.mj_jacSite(m, d, self.jacp, self.jacr, self.site)
        mujoco.mj_fullM(m, self.mass, d.qM)
        (
            c.ee_pos,
            c.ee_ori_mat,
            c.ee_pos_vel,
            c.ee_ori_vel,
            c.joint_pos,
            c.joint_vel,
            c.J_pos,
            c.J_ori,
            c.J_full,
            c.mass_matrix,
            c.torques,
        ) = self._law(
            d.site_xpos[self.site],
            d.site_xmat[self.site],
            self.jacp,
            self.jacr,
            d.qpos,
            d.qvel,
            self.qpos_index,
            self.qvel_index,
            self.arm.start,
            self.arm.stop,
            self.mass,
            c.goal_pos,
            c.goal_ori,
            c.kp,
            c.kd,
            d.qfrc_bias,
            c.initial_joint,
        )
        c.new_update = True
        # SingleArm.control: clip (as np.clip, NaN included, for bounds that are not zero: ``supports``), the
        # gripper (its own stateful action format), the actuators
        robot.torques = np.minimum(np.maximum(c.torques, self.low), self.high)
        grip = self._grip(robot.gripper, action[self.control_dim :])
        ctrl = d.ctrl
        ctrl[self.grip_actuators] = self.grip_bias + self.grip_weight * grip
        ctrl[self.arm_actuators] = robot.torques

    def run(self, m: Any, d: Any, action: np.ndarray, n: int, c_functions: tuple) -> None:
        """``n`` substeps that set no goal, each ``mj_step1``, this call's arithmetic and ``mj_step2``, as one
        compiled loop (``osc_law.osc_substeps``; ``c_functions``: ``mujoco_c_functions()``): robosuite's
        arithmetic as ``__call__`` does it, with the Python of 24 substeps gone. The controller, robot and
        gripper keep the last substep's state, as after ``n`` calls (nothing reads them in between)."""
        c, robot, gripper = self.controller, self.robot, self.robot.gripper
        grip_action = action[self.control_dim :]
        law, robot.torques, gripper.current_action = self._substeps(
            n,
            *c_functions,
            m._address,
            d._address,
            self.site,
            d.site_xpos,
            d.site_xmat,
            self.jacp,
            self.jacr,
            self.mass,
            d.qM,
            d.qpos,
            d.qvel,
            d.qfrc_bias,
            d.ctrl,
            self.qpos_index,
            self.qvel_index,
            self.arm.start,
            self.arm.stop,
            c.goal_pos,
            c.goal_ori,
            c.kp,
            c.kd,
            c.initial_joint,
            self.low,
            self.high,
            self.arm_actuators,
            self.grip_actuators,
            self.grip_bias,
            self.grip_weight,
            self._grip_step(gripper, grip_action) * np.sign(grip_action),
            np.asarray(gripper.current_action, dtype=np.float64),
        )
        (
            c.ee_pos,
            c.ee_ori_mat,
            c.ee_pos_vel,
            c.ee_ori_vel,
            c.joint_pos,
            c.joint_vel,
            c.J_pos,
            c.J_ori,
            c.J_full,
            c.mass_matrix,
            c.torques,
        ) = law
        c.new_update = True

    def _grip(self, gripper: Any, action: np.ndarray) -> np.ndarray:
        """``PandaGripper.format_action(action)`` (every LIBERO robot's gripper), its operations in its order:
        ``clip(current + [-1, 1] * speed * sign(action), -1, 1)``, without np.clip's Python layers (the
        minimum of the maximum is np.clip's result where no bound is a signed zero)."""
        step = self._grip_step(gripper, action)
        gripper.current_action = np.minimum(
            np.maximum(gripper.current_action + step * np.sign(action), -1.0), 1.0
        )
        return gripper.current_action

    def _grip_step(self, gripper: Any, action: np.ndarray) -> np.ndarray:
        """``[-1, 1] * speed``, the gripper action's change per unit of command sign (kept until the speed
        changes), after checking the command's size."""
        assert len(action) == gripper.dof
        if gripper.speed != self.grip_speed:
            self.grip_speed, self.grip_step = gripper.speed, np.array([-1.0, 1.0]) * gripper.speed
        return self.grip_step


@functools.cache
def mujoco_c_functions() -> tuple | None:
    """MuJoCo's ``mj_step1``, ``mj_step2``, ``mj_jacSite`` and ``mj_fullM`` as C function pointers of the
    library the Python bindings loaded (the shared object beside them), pointer arguments as integers, for
    ``osc_law.osc_substeps``; None where that library is not found or is another version, and the substeps
    then run one Python call at a time. A MuJoCo error (not a warning) inside the compiled loop ends the
    process with MuJoCo's message instead of raising: the bindings' error interception is theirs."""
    import ctypes
    import os

    import mujoco

    path = os.path.join(
        os.path.dirname(mujoco.__file__), f"libmujoco.so.{mujoco.__version__}"
    )  # Linux wheels
    if not os.path.exists(path):
        return None
    lib = ctypes.CDLL(path)  # already loaded by the bindings: the same handle, the same global state
    lib.mj_versionString.restype = ctypes.c_char_p
    if lib.mj_versionString().decode() != mujoco.mj_versionString():
        return None
    ptr, i32 = ctypes.c_uint64, ctypes.c_int

    def fn(name: str, *args: Any) -> Any:
        return ctypes.CFUNCTYPE(None, *args)(ctypes.cast(getattr(lib, name), ctypes.c_void_p).value)

    return (
        fn("mj_step1", ptr, ptr),
        fn("mj_step2", ptr, ptr),
        fn("mj_jacSite", ptr, ptr, ptr, ptr, i32),
        fn("mj_fullM", ptr, ptr, ptr),
    )


def arm_substeps(raw: Any) -> list[ArmSubstep]:
    """One :class:`ArmSubstep` per robot of ``raw``; build them again after every reset (a hard one
    rebuilds the simulator and may rebuild the robots)."""
    return [ArmSubstep(robot) for robot in raw.robots]


def control_step(
    raw: Any, action: np.ndarray, arms: list[ArmSubstep], forwarded: bool = False
) -> tuple[float, bool]:
    """Apply one action as robosuite's ``MujocoEnv.step`` and LIBERO's override would, without building an
    observation (the env's observables are its caller's business); returns (reward, success). ``arms``:
    ``arm_substeps(raw)`` of the current episode. ``forwarded``: the MjData already holds the forward pass of
    its state (the env ran ``mj_forward`` after the last step and nothing changed it since), which the
    policy substep's own forward pass would compute again, value for value; it is skipped."""
    import mujoco

    if raw.done:
        raise ValueError("executing action in terminated episode")
    if len(action) != raw.action_dim:
        raise ValueError(
            f"environment got invalid action dimension -- expected {raw.action_dim}, got {len(action)}"
        )
    raw.timestep += 1
    sim = raw.sim
    m, d = sim.model._model, sim.data._data  # read per step: a snapshot restore replaces the MjData
    # robosuite's _update_observables, less the disabled observables, whose update is a no-op
    live = [o for o in raw._observables.values() if o.is_enabled()]
    parts, cut = [], 0
    for arm in arms:
        parts.append(action[cut : cut + arm.robot.action_dim])
        cut += arm.robot.action_dim
    substeps = int(raw.control_timestep / raw.model_timestep)
    c_functions = mujoco_c_functions() if len(arms) == 1 and not live else None
    for i in range(substeps):
        if i == 0:  # the policy substep: robosuite's own, less the controller's repeated forward pass
            if not forwarded:
                mujoco.mj_forward(m, d)
            with _ForwardDone(sim):
                raw._pre_action(action, True)
            mujoco.mj_step(m, d)
        elif (
            c_functions is not None
        ):  # the other substeps in one compiled loop: no observable samples between
            arms[0].run(m, d, parts[0], substeps - 1, c_functions)
            break
        else:
            mujoco.mj_step1(m, d)
            for arm, part in zip(arms, parts):
                arm(m, d, part)
            mujoco.mj_step2(m, d)
        for observable in live:
            observable.update(timestep=raw.model_timestep, obs_cache=raw._obs_cache)
    raw.cur_time += raw.control_timestep  # all at once, as robosuite does
    reward, _, _ = raw._post_action(action)
    return float(reward), bool(raw._check_success())
