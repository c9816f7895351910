"""Rigid-motion helpers (pure numpy): SE(3) exponential, SO(3) logarithm (θu), pose errors.

Twists ξ = (ν, ω) are expressed in the moving (body) frame: a pose T_w_c moved by the body
twist ξ for a time t becomes T_w_c · exp(t ξ^).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.errors import InvalidInputError, NonFiniteError, ShapeMismatchError
from controllers.interaction import as_real


def _array(x, name: str, shape: tuple | None = None) -> np.ndarray:
    """x as a finite real float array (of ``shape`` if given), else a project error."""
    a = as_real(x, name)
    if shape is not None and a.shape != shape:
        raise ShapeMismatchError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return a


def skew(w: np.ndarray) -> np.ndarray:
    """[w]× (3×3) so that [w]× x = w × x."""
    x, y, z = _array(w, "w", (3,))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """exp(ξ^) (4×4) of a twist ξ = (ν, ω) (closed form, exact for any |ω|).

    R = I + a[ω]× + b[ω]×², t = (I + b[ω]× + c[ω]×²) ν with a = sin θ/θ, b = (1 − cos θ)/θ²,
    c = (θ − sin θ)/θ³ (series near θ = 0); written with scalars (it runs every servo step).
    """
    xi = as_real(xi, "a twist ξ")
    if xi.shape != (6,):
        raise ShapeMismatchError(f"a twist has shape (6,), got {xi.shape}")
    vx, vy, vz, wx, wy, wz = xi.tolist()
    th2 = wx * wx + wy * wy + wz * wz
    th = math.sqrt(th2)
    if th < 1e-8:
        a, b, c = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0, 1.0 / 6.0 - th2 / 120.0
    else:
        sn, cs = math.sin(th), math.cos(th)
        a, b, c = sn / th, (1.0 - cs) / th2, (th - sn) / (th2 * th)
    # [ω]×² = ωωᵀ − θ² I
    xx, yy, zz, xy, xz, yz = wx * wx, wy * wy, wz * wz, wx * wy, wx * wz, wy * wz
    W = ((0.0, -wz, wy), (wz, 0.0, -wx), (-wy, wx, 0.0))
    W2 = ((xx - th2, xy, xz), (xy, yy - th2, yz), (xz, yz, zz - th2))
    v = (vx, vy, vz)
    rows = []
    for i in range(3):
        R = [(1.0 if i == j else 0.0) + a * W[i][j] + b * W2[i][j] for j in range(3)]
        V = [(1.0 if i == j else 0.0) + b * W[i][j] + c * W2[i][j] for j in range(3)]
        rows.append((*R, V[0] * v[0] + V[1] * v[1] + V[2] * v[2]))
    return np.array([*rows, (0.0, 0.0, 0.0, 1.0)])


def so3_log(R: np.ndarray) -> np.ndarray:
    """θu (3,) with R = exp([θu]×), θ ∈ [0, π] (robust near 0 and π)."""
    R = _array(R, "R", (3, 3))
    cos = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
    th = float(np.arccos(cos))
    axis_sin = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0
    if th < 1e-6:
        return axis_sin
    if np.pi - th > 1e-4:
        return th * axis_sin / np.sin(th)
    # near π: u from the diagonal of (R + I)/2 = u uᵀ
    B = (R + np.eye(3)) / 2.0
    k = int(np.argmax(np.diag(B)))
    u = B[:, k] / np.sqrt(B[k, k])
    if np.dot(u, axis_sin) < 0:
        u = -u
    return th * u / np.linalg.norm(u)


def pose_error(T_w_a: np.ndarray, T_w_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, θu) of T_a_b = T_w_a⁻¹ T_w_b: the pose of b in a (translation in m, θu in rad)."""
    T_w_a, T_w_b = _array(T_w_a, "T_w_a", (4, 4)), _array(T_w_b, "T_w_b", (4, 4))
    R = T_w_a[:3, :3].T @ T_w_b[:3, :3]
    t = T_w_a[:3, :3].T @ (T_w_b[:3, 3] - T_w_a[:3, 3])
    return t, so3_log(R)


def rotation_angle(R: np.ndarray) -> np.ndarray | float:
    """The angle θ ∈ [0, π] (rad) of rotations R (..., 3, 3): cos θ = (tr R − 1)/2, clipped.
    The one rotation-angle function of the project (a float for a single 3×3)."""
    R = as_real(R, "rotation R")
    if R.ndim == 2:
        try:
            c = 0.5 * (float(R[0, 0]) + float(R[1, 1]) + float(R[2, 2]) - 1.0)
        except IndexError:
            raise ShapeMismatchError(f"a rotation is 3×3, got {R.shape}") from None
        return math.acos(min(1.0, max(-1.0, c)))
    if R.shape[-2:] != (3, 3):
        raise ShapeMismatchError(f"rotations are (..., 3, 3), got {R.shape}")
    c = np.clip(0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0), -1.0, 1.0)
    return np.arccos(c)


def offset_pose(T_world_a: np.ndarray, translation: np.ndarray, theta_u: np.ndarray) -> np.ndarray:
    """T_world_a · [exp([θu]×), t]: the pose moved by ``translation`` (m, axes of a) and rotated
    by the rotation vector ``theta_u`` (rad, axes of a) about its own origin — e.g. a start
    pose ~1 mm / ~1° from the desired camera pose."""
    T = as_transform(T_world_a, "T_world_a")
    t = as_real(translation, "translation")
    w = as_real(theta_u, "θu")
    if t.shape != (3,) or w.shape != (3,):
        raise ShapeMismatchError(f"translation and θu must be 3-vectors, got {t.shape}, {w.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(w))):
        raise NonFiniteError("translation and θu must be finite")
    D = np.eye(4)
    D[:3, :3] = se3_exp(np.concatenate([np.zeros(3), w]))[:3, :3]
    D[:3, 3] = t
    return T @ D


def transform_points(T_a_b: np.ndarray, X_b: np.ndarray) -> np.ndarray:
    """Points (..., 3) expressed in b → expressed in a."""
    T = _array(T_a_b, "T_a_b", (4, 4))
    X = _array(X_b, "X_b")
    if X.ndim < 1 or X.shape[-1] != 3:
        raise ShapeMismatchError(f"points must have shape (..., 3), got {X.shape}")
    return X @ T[:3, :3].T + T[:3, 3]


def invert(T_a_b: np.ndarray) -> np.ndarray:
    """T_b_a = T_a_b⁻¹ (4×4)."""
    T = _array(T_a_b, "T_a_b", (4, 4))
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def make_transform(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    """T (4×4) from a 3×3 rotation and a translation (3,)."""
    T = np.eye(4)
    T[:3, :3] = _array(R, "R", (3, 3))
    T[:3, 3] = _array(p, "p", (3,))
    return T


def as_transform(T: np.ndarray, name: str = "T") -> np.ndarray:
    """Validate a 4×4 rigid transform (proper rotation, last row 0 0 0 1); return a copy."""
    T = np.array(_array(T, name))
    if T.shape != (4, 4):
        raise ShapeMismatchError(f"{name} must be a 4x4 homogeneous transform, got {T.shape}")
    if not np.all(np.isfinite(T)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    R = T[:3, :3]
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise InvalidInputError(f"{name}: last row must be (0, 0, 0, 1), got {T[3]}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise InvalidInputError(f"{name}: rotation block is not a proper rotation matrix:\n{R}")
    return T


def so3_log_batch(R: np.ndarray) -> np.ndarray:
    """θu (..., 3) of rotations R (..., 3, 3); so3_log for the few near θ = π."""
    R = _array(R, "R")
    if R.ndim < 2 or R.shape[-2:] != (3, 3):
        raise ShapeMismatchError(f"rotations are (..., 3, 3), got {R.shape}")
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(cos)
    a = 0.5 * np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]],
        axis=-1,
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(th < 1e-6, 1.0, th / np.sin(th))
    out = a * scale[..., None]
    near_pi = np.pi - th <= 1e-4
    if np.any(near_pi):
        flat_R = R.reshape(-1, 3, 3)
        flat = out.reshape(-1, 3)
        for i in np.flatnonzero(near_pi.reshape(-1)):
            flat[i] = so3_log(flat_R[i])
        out = flat.reshape(out.shape)
    return out


def se3_exp_batch(xi: np.ndarray) -> np.ndarray:
    """exp(ξ^) (B, 4, 4) of twists ξ = (ν, ω) (B, 6) (m, rad): se3_exp, vectorized."""
    xi = _array(xi, "xi")
    if xi.ndim != 2 or xi.shape[1] != 6:
        raise ShapeMismatchError(f"twists are (B, 6), got {xi.shape}")
    R, t = se3_exp_batch_unchecked(xi)
    T = np.zeros((xi.shape[0], 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    T[:, 3, 3] = 1.0
    return T


def se3_exp_batch_unchecked(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """exp(ξ^) of twists ξ = (ν, ω) (B, 6) already shaped (a NaN twist gives a NaN pose, no
    check: the batched servo's every step) as (R (B, 3, 3), t (B, 3)): the closed form of
    :func:`se3_exp`, R = I + a[ω]× + b[ω]×², t = ν + b ω×ν + c ω×(ω×ν)."""
    v, w = xi[:, :3], xi[:, 3:]
    th2 = (w * w).sum(axis=1)
    th = np.sqrt(th2)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    th2s = ths * ths
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(ths) / ths)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(ths)) / th2s)
    c = np.where(small, 1.0 / 6.0 - th2 / 120.0, (ths - np.sin(ths)) / (th2s * ths))
    wxv = _cross(w, v)
    t = v + b[:, None] * wxv + c[:, None] * _cross(w, wxv)
    W = np.zeros((len(xi), 3, 3))
    W[:, 0, 1], W[:, 0, 2], W[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    W[:, 1, 0], W[:, 2, 0], W[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    R = a[:, None, None] * W + b[:, None, None] * (W @ W)
    R[:, 0, 0] += 1.0
    R[:, 1, 1] += 1.0
    R[:, 2, 2] += 1.0
    return R, t


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (B, 3) arrays (np.cross's axis handling costs more than the maths)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out
