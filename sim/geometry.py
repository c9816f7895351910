"""Homogeneous transforms. ``T_a_b`` is the pose of frame b in frame a (4×4): p_a = T_a_b p_b.

Pure numpy (no MuJoCo). Every function returns a fresh array.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import InvalidInputError, NonFiniteError, ShapeMismatchError


def as_transform(T: np.ndarray, name: str = "T") -> np.ndarray:
    """Validate a 4×4 rigid transform (orthonormal rotation, last row 0 0 0 1); return a copy."""
    T = np.array(T, dtype=float)
    if T.shape != (4, 4):
        raise ShapeMismatchError(f"{name} must be 4x4, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    R = T[:3, :3]
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise InvalidInputError(f"{name} last row must be (0, 0, 0, 1), got {T[3]}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InvalidInputError(f"{name} rotation is not a proper rotation matrix:\n{R}")
    return T


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """T from a 3×3 rotation and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(p, dtype=float)
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """T⁻¹ of a rigid transform: T_b_a from T_a_b."""
    T = np.asarray(T, dtype=float)
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Points (n, 3) in frame b → the same points in frame a."""
    P = np.asarray(points_b, dtype=float)
    return P @ np.asarray(T_a_b[:3, :3]).T + np.asarray(T_a_b[:3, 3])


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
