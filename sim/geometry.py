"""Homogeneous transforms. ``T_a_b`` is the pose of frame b in frame a (4×4): p_a = T_a_b p_b.

Pure numpy (no MuJoCo). Every function returns a fresh array.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import InvalidInputError
from controllers.lie import as_transform, make_transform, transform_points
from controllers.lie import invert as inverse

__all__ = [
    "as_transform",
    "inverse",
    "look_at_optical",
    "make_transform",
    "rot_x",
    "rot_y",
    "rot_z",
    "rotation_angle",
    "transform_points",
]


def rot_x(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def look_at_optical(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0, 0, 1)) -> np.ndarray:
    """Pose T_world_cam of an OPTICAL camera (x right, y down, z fwd) at ``eye`` facing ``target``.

    The image "up" (−y) is as close as possible to the world direction ``up``.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    if np.linalg.norm(z) < 1e-9:
        raise InvalidInputError("look_at: eye and target coincide")
    z /= np.linalg.norm(z)
    up = np.asarray(up, dtype=float)
    x = np.cross(z, up)  # right = forward × up (for y down)
    if np.linalg.norm(x) < 1e-9:
        raise InvalidInputError("look_at: viewing direction parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.column_stack([x, y, z]), eye)


def rotation_angle(R: np.ndarray) -> float:
    """Angle (rad) of a rotation matrix."""
    c = (np.trace(np.asarray(R)) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))
