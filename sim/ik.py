"""A small damped-least-squares IK on the MuJoCo model (for placing things and for tests).

Not a controller: the kinematics used for control live in ``controllers`` (Pinocchio). This
uses its own scratch ``MjData``, so it never touches a World's state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controllers.camera import R_MJCAM_CAM
from sim.geometry import as_transform, make_transform
from sim.gl import mujoco
from sim.robot_description import ARM_JOINT_NAMES
from sim.scene import WRIST_CAMERA


@dataclass(frozen=True, eq=False)
class IKResult:
    """``q`` (7,), whether it ``converged``, final position (m) / rotation (rad) errors."""

    q: np.ndarray
    converged: bool
    position_error: float
    rotation_error: float
    iterations: int


def _log_so3(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R).ravel())
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def camera_pose(model: mujoco.MjModel, q: np.ndarray) -> np.ndarray:
    """T_world_cam (OPTICAL frame) of the wrist camera at joint configuration q (7,)."""
    data = mujoco.MjData(model)
    qadr = [model.joint(n).qposadr[0] for n in ARM_JOINT_NAMES]
    data.qpos[qadr] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    mujoco.mj_camlight(model, data)
    cid = model.camera(WRIST_CAMERA).id
    return make_transform(data.cam_xmat[cid].reshape(3, 3) @ R_MJCAM_CAM, data.cam_xpos[cid])


def solve_camera_ik(
    model: mujoco.MjModel,
    T_world_cam: np.ndarray,
    q_init: np.ndarray,
    *,
    max_iter: int = 300,
    damping: float = 1e-3,
    tol_pos: float = 1e-6,
    tol_rot: float = 1e-6,
    q_rest: np.ndarray | None = None,
    rest_gain: float = 0.05,
) -> IKResult:
    """Joint configuration putting the OPTICAL wrist camera at ``T_world_cam``.

    Damped least squares with joint limits clamped; ``q_rest`` adds a small null-space pull
    towards a comfortable configuration. Deterministic (no random restarts).
    """
    T = as_transform(T_world_cam, "T_world_cam")
    R_des_mj = T[:3, :3] @ R_MJCAM_CAM
    data = mujoco.MjData(model)
    qadr = np.array([model.joint(n).qposadr[0] for n in ARM_JOINT_NAMES])
    dadr = np.array([model.joint(n).dofadr[0] for n in ARM_JOINT_NAMES])
    lim = np.array([model.jnt_range[model.joint(n).id] for n in ARM_JOINT_NAMES])
    cid = model.camera(WRIST_CAMERA).id
    body = model.cam_bodyid[cid]
    q = np.clip(np.asarray(q_init, dtype=float).copy(), lim[:, 0], lim[:, 1])
    jacp = np.zeros((3, model.nv))
    jacr = np.zeros((3, model.nv))
    ep = er = np.inf
    it = 0
    for _it in range(1, max_iter + 1):
        it = _it
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_camlight(model, data)
        p = data.cam_xpos[cid].copy()
        R = data.cam_xmat[cid].reshape(3, 3)
        e_p = T[:3, 3] - p
        e_r = R @ _log_so3(R.T @ R_des_mj)  # world-frame rotation error
        ep, er = float(np.linalg.norm(e_p)), float(np.linalg.norm(e_r))
        if ep < tol_pos and er < tol_rot:
            break
        mujoco.mj_jac(model, data, jacp, jacr, p, body)
        J = np.vstack([jacp[:, dadr], jacr[:, dadr]])
        e = np.concatenate([e_p, e_r])
        JJt = J @ J.T + damping * np.eye(6)
        dq = J.T @ np.linalg.solve(JJt, e)
        if q_rest is not None:
            N = np.eye(7) - np.linalg.pinv(J) @ J
            dq += rest_gain * N @ (np.asarray(q_rest) - q)
        step = np.linalg.norm(dq)
        if step > 0.3:
            dq *= 0.3 / step
        q = np.clip(q + dq, lim[:, 0], lim[:, 1])
    return IKResult(
        q=q,
        converged=bool(ep < 1e-4 and er < 1e-4),
        position_error=ep,
        rotation_error=er,
        iterations=it,
    )
