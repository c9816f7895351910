"""The camera-rig seam: what a world gives the servo loop and what it takes from it.

A *camera rig* is anything that carries a camera: the paper's free-flying camera
(:class:`sim.free_camera.FreeCamera`) or the MuJoCo Panda with its wrist camera
(:class:`sim.panda_rig.PandaRig`). The loop (:mod:`controllers.servo`) only sees this
interface::

    frame = rig.reset(T_world_cam, image)   # put the camera at a pose (optical frame), observe
    cmd = rig.plan(frame, v)                # what the rig will do with the camera twist v
    frame = rig.advance(cmd, image)         # hold it for one control period, observe

``plan`` is where an arm maps the twist to joint velocities (and says what it could not do:
a joint limit, a singular configuration, a saturated velocity); ``advance`` moves the world.
Rigs know nothing of IBVS. Poses: ``T_a_b`` is the pose of frame b in frame a; the camera
frame is the optical frame of :mod:`controllers.camera`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from controllers.camera import Intrinsics
from controllers.errors import InvalidInputError
from controllers.interaction import as_real_number


@dataclass(frozen=True, eq=False)
class Frame:
    """What a rig observes at one instant.

    time (s); T_world_cam (4×4) the true optical-frame pose; points_cam (n, 3) the target's
    points in the optical frame (true, for evaluation and for the ideal sensor); pixels (n, 2)
    their exact projection p = K m through the true intrinsics (eqs. 1–2); in_view (n,) the
    house rule for visible (:func:`controllers.camera.in_image`); image (H, W, 3) uint8 when
    the sensor asked for one; q the joint positions of an arm (None for the free camera).
    """

    time: float
    T_world_cam: np.ndarray
    points_cam: np.ndarray
    pixels: np.ndarray
    in_view: np.ndarray
    image: np.ndarray | None = None
    q: np.ndarray | None = None

    @property
    def depths(self) -> np.ndarray:
        """True depths Z_i (n,) in the optical frame."""
        return self.points_cam[:, 2]


@dataclass(frozen=True, eq=False)
class RigCommand:
    """What a rig will do with a requested camera twist v = (ν, ω) (optical frame).

    achieved: the twist it will actually produce (damped, scaled or clamped);
    actuation: the low-level command (q̇ of an arm, None for the free camera);
    joint_limit: a joint would pass its limit (the command was clamped);
    singular: the arm is at a singular configuration; saturated: velocity limits scaled it.
    """

    twist: np.ndarray
    achieved: np.ndarray
    actuation: np.ndarray | None = None
    joint_limit: bool = False
    singular: bool = False
    saturated: bool = False


@runtime_checkable
class CameraRig(Protocol):
    """A world that carries the camera (see the module docstring)."""

    intrinsics: Intrinsics
    width: int
    height: int
    control_period: float

    def reset(self, T_world_cam: np.ndarray, image: bool) -> Frame: ...

    def plan(self, frame: Frame, twist: np.ndarray) -> RigCommand: ...

    def advance(self, command: RigCommand, image: bool) -> Frame: ...

    def close(self) -> None: ...


def check_joint_speed_limit(limit, name: str = "joint velocity limit") -> float:
    """A limit on every joint speed |q̇_i| (rad/s) named ``name``: a real number, finite and
    > 0; InvalidInputError otherwise."""
    x = as_real_number(limit, name)
    if not (math.isfinite(x) and x > 0.0):
        raise InvalidInputError(f"{name} must be finite and > 0 rad/s, got {limit!r}")
    return x
