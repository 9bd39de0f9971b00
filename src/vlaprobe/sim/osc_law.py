"""robosuite's operational-space control law for one substep, compiled: ``Controller.update``'s reads of the
arm and ``OperationalSpaceController.run_controller`` (uncoupled, no interpolators) as one numba function.

It is robosuite's arithmetic in its order: its own compiled kernels (``orientation_error``,
``opspace_matrices``, ``nullspace_torques``), called with arrays of the layouts robosuite gives them (the
column gathers in Fortran order, as numpy's fancy indexing makes them, and ``np.concatenate`` keeps), and
BLAS for every product, as numpy's ``dot`` is. What it saves is the forty-odd numpy calls around them, 75 of
a substep's 100 µs. ``tests/test_sim.py`` holds it to robosuite's own step bit for bit, layouts included.
``osc_substeps`` runs a control step's 24 substeps after the policy substep as one compiled loop: MuJoCo's
``mj_step1``, ``mj_jacSite``, ``mj_fullM`` and ``mj_step2`` called through their C entry points (function
pointers passed in, so the loop caches), the law, the torque clip and the gripper's action between them.
A module of its own so that numba caches it (module-level functions, compiled once per machine): importing
it imports robosuite.
"""

from __future__ import annotations

import numba
import numpy as np
from robosuite.utils.control_utils import nullspace_torques, opspace_matrices, orientation_error


@numba.njit(cache=True)
def osc_law(
    site_xpos,
    site_xmat,
    jacp,
    jacr,
    qpos,
    qvel,
    qpos_index,
    qvel_index,
    a0,
    a1,
    mass,
    goal_pos,
    goal_ori,
    kp,
    kd,
    qfrc_bias,
    initial_joint,
):
    """The controller's state after ``Controller.update`` and its torques before clipping, from the site's
    pose, ``mj_jacSite``'s Jacobians, ``mj_fullM``'s mass matrix and the arm's dofs ``a0:a1``: (ee_pos,
    ee_ori_mat, ee_pos_vel, ee_ori_vel, joint_pos, joint_vel, J_pos, J_ori, J_full, mass_matrix, torques)."""
    ee_pos = site_xpos.copy()
    ee_ori_mat = site_xmat.reshape((3, 3)).copy()
    ee_pos_vel = np.dot(jacp, qvel)
    ee_ori_vel = np.dot(jacr, qvel)
    joint_pos = qpos[qpos_index]
    joint_vel = qvel[qvel_index]
    j_pos = np.asfortranarray(jacp[:, a0:a1])
    j_ori = np.asfortranarray(jacr[:, a0:a1])
    j_full = np.asfortranarray(np.concatenate((j_pos, j_ori)))
    mass_matrix = np.asfortranarray(mass[a0:a1, a0:a1])
    ori_error = orientation_error(goal_ori.copy(), ee_ori_mat)
    desired_force = (goal_pos - ee_pos) * kp[0:3] + (-ee_pos_vel) * kd[0:3]
    desired_torque = ori_error * kp[3:6] + (-ee_ori_vel) * kd[3:6]
    _, lambda_pos, lambda_ori, nullspace = opspace_matrices(mass_matrix, j_full, j_pos, j_ori)
    wrench = np.concatenate((np.dot(lambda_pos, desired_force), np.dot(lambda_ori, desired_torque)))
    torques = np.dot(j_full.T, wrench) + qfrc_bias[qvel_index]
    torques = torques + nullspace_torques(mass_matrix, nullspace, initial_joint, joint_pos, joint_vel)
    return (
        ee_pos,
        ee_ori_mat,
        ee_pos_vel,
        ee_ori_vel,
        joint_pos,
        joint_vel,
        j_pos,
        j_ori,
        j_full,
        mass_matrix,
        torques,
    )


@numba.njit(cache=True)
def _substep(
    step1,
    step2,
    jac_site,
    full_m,
    m,
    d,
    site,
    site_xpos,
    site_xmat,
    jacp,
    jacr,
    mass,
    qm,
    qpos,
    qvel,
    qfrc_bias,
    ctrl,
    qpos_index,
    qvel_index,
    a0,
    a1,
    goal_pos,
    goal_ori,
    kp,
    kd,
    initial_joint,
    low,
    high,
    arm_actuators,
    grip_actuators,
    grip_bias,
    grip_weight,
    grip_delta,
    grip,
):
    """One substep that sets no goal: ``mj_step1``, ``ArmSubstep.__call__``'s arithmetic in its order, and
    ``mj_step2``; returns (the law's outputs, the clipped torques, the gripper's new action)."""
    step1(m, d)
    jac_site(m, d, jacp.ctypes.data, jacr.ctypes.data, site)
    full_m(m, mass.ctypes.data, qm.ctypes.data)
    law = osc_law(
        site_xpos[site],
        site_xmat[site],
        jacp,
        jacr,
        qpos,
        qvel,
        qpos_index,
        qvel_index,
        a0,
        a1,
        mass,
        goal_pos,
        goal_ori,
        kp,
        kd,
        qfrc_bias,
        initial_joint,
    )
    torques = np.minimum(np.maximum(law[10], low), high)
    grip = np.minimum(np.maximum(grip + grip_delta, -1.0), 1.0)
    ctrl[grip_actuators] = grip_bias + grip_weight * grip
    ctrl[arm_actuators] = torques
    step2(m, d)
    return law, torques, grip


@numba.njit(cache=True)
def osc_substeps(
    n,
    step1,
    step2,
    jac_site,
    full_m,
    m,
    d,
    site,
    site_xpos,
    site_xmat,
    jacp,
    jacr,
    mass,
    qm,
    qpos,
    qvel,
    qfrc_bias,
    ctrl,
    qpos_index,
    qvel_index,
    a0,
    a1,
    goal_pos,
    goal_ori,
    kp,
    kd,
    initial_joint,
    low,
    high,
    arm_actuators,
    grip_actuators,
    grip_bias,
    grip_weight,
    grip_delta,
    grip,
):
    """``n`` >= 1 substeps of one arm under a fixed goal and gripper command (``grip_delta``: the gripper
    speed times the command's sign, added to its action at each substep); returns the last substep's
    (law outputs, torques, gripper action), which the controller, robot and gripper keep."""
    out = _substep(
        step1,
        step2,
        jac_site,
        full_m,
        m,
        d,
        site,
        site_xpos,
        site_xmat,
        jacp,
        jacr,
        mass,
        qm,
        qpos,
        qvel,
        qfrc_bias,
        ctrl,
        qpos_index,
        qvel_index,
        a0,
        a1,
        goal_pos,
        goal_ori,
        kp,
        kd,
        initial_joint,
        low,
        high,
        arm_actuators,
        grip_actuators,
        grip_bias,
        grip_weight,
        grip_delta,
        grip,
    )
    for _ in range(n - 1):
        out = _substep(
            step1,
            step2,
            jac_site,
            full_m,
            m,
            d,
            site,
            site_xpos,
            site_xmat,
            jacp,
            jacr,
            mass,
            qm,
            qpos,
            qvel,
            qfrc_bias,
            ctrl,
            qpos_index,
            qvel_index,
            a0,
            a1,
            goal_pos,
            goal_ori,
            kp,
            kd,
            initial_joint,
            low,
            high,
            arm_actuators,
            grip_actuators,
            grip_bias,
            grip_weight,
            grip_delta,
            out[2],
        )
    return out
