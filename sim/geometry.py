"""Homogeneous transforms. ``T_a_b`` is the pose of frame b in frame a (4×4): p_a = T_a_b p_b.

Pure numpy (no MuJoCo). Every function returns a fresh array.
"""

from __future__ import annotations

import numpy as np

from controllers.errors import InvalidInputError
from controllers.lie import as_transform, make_transform, transform_points

__all__ = [
    "as_transform",
    "look_at_optical",
    "make_transform",
    "transform_points",
]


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
