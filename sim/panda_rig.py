"""The MuJoCo Panda with its wrist camera as a camera rig (:class:`controllers.rig.CameraRig`).

One source of truth for the robot: the example-robot-data URDF builds both the MuJoCo scene
(:mod:`sim.scene`) and the Pinocchio model (:func:`build_kinematics`). The rig maps the camera
twist (optical frame) to joint velocities by damped least squares on Pinocchio's LOCAL camera
Jacobian (:func:`controllers.kinematics.twist_to_joint_velocities`: velocity limits, null-space
joint-limit avoidance, position clamp) and MuJoCo holds them for one control period.

``reset(T_world_cam)`` solves the inverse kinematics from the configuration the arm is in
(so the sequence desired pose → start pose of a run is deterministic) and puts the arm there
at rest. Knows nothing of IBVS.
"""

from __future__ import annotations

import numpy as np

from controllers.kinematics import (
    DLSConfig,
    PandaKinematics,
    inverse_kinematics,
    twist_to_joint_velocities,
)
from controllers.rig import Frame, RigCommand, check_joint_speed_limit
from sim.robot_description import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    HAND_LINK,
    panda_urdf_path,
    share_dir,
)
from sim.scene import FINGER_OPENING, T_HAND_CAM
from sim.world import Observation, World

#: σ_min of the camera Jacobian below which the arm counts as singular (an outcome)
SINGULAR_SIGMA = 1e-3


def build_kinematics() -> PandaKinematics:
    """Pinocchio model of the same example-robot-data URDF as the scene, camera frame added."""
    return PandaKinematics.from_urdf(
        panda_urdf_path(),
        share_dir(),
        T_HAND_CAM,
        ARM_JOINT_NAMES,
        HAND_LINK,
        {name: FINGER_OPENING for name in FINGER_JOINT_NAMES},
    )


class PandaRig:
    """A :class:`sim.world.World` driven through the Pinocchio kinematics (module docstring)."""

    def __init__(
        self,
        world: World,
        kinematics: PandaKinematics,
        dls: DLSConfig,
        joint_velocity_limit: float | None = None,
    ) -> None:
        """``joint_velocity_limit`` (rad/s): a fault option, every |q̇_i| clipped to it after the
        DLS solution (a drive that saturates: the direction of q̇ is not kept, the achieved
        camera twist is J q̇ of the clipped q̇ and the command says ``saturated``)."""
        if joint_velocity_limit is not None:
            joint_velocity_limit = check_joint_speed_limit(
                joint_velocity_limit, "joint_velocity_limit"
            )
        self.joint_velocity_limit = joint_velocity_limit
        self.world = world
        self.kinematics = kinematics
        self.dls = dls
        self.intrinsics = world.intrinsics
        cam = world.config.camera
        self.width, self.height = cam.width, cam.height
        self.control_period = world.config.control_period

    def _frame(self, obs: Observation) -> Frame:
        proj = self.world.project_target()
        return Frame(
            obs.time, obs.T_world_cam, proj.points_cam, proj.pixels, proj.in_view, obs.image, obs.q
        )

    def reset(self, T_world_cam: np.ndarray, image: bool) -> Frame:
        q = inverse_kinematics(self.kinematics, T_world_cam, self.world.q)
        return self._frame(self.world.reset(q, render=image))

    def plan(self, frame: Frame, twist: np.ndarray) -> RigCommand:
        res = twist_to_joint_velocities(
            self.kinematics, frame.q, twist, self.dls, dt=self.control_period
        )
        qdot, achieved, saturated = res.qdot, res.achieved_twist, res.velocity_saturated
        lim = self.joint_velocity_limit
        if lim is not None and float(np.max(np.abs(qdot))) > lim:
            qdot = np.clip(qdot, -lim, lim)
            achieved = self.kinematics.camera_jacobian(frame.q) @ qdot
            saturated = True
        return RigCommand(
            twist=twist,
            achieved=achieved,
            actuation=qdot,
            joint_limit=res.position_clamped,
            singular=res.singular and res.sigma_min < SINGULAR_SIGMA,
            saturated=saturated,
        )

    def advance(self, command: RigCommand, image: bool) -> Frame:
        return self._frame(self.world.step(command.actuation, render=image))

    def close(self) -> None:
        self.world.close()
