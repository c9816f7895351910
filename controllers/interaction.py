"""The interaction matrix of image points (section II-B of the paper).

Notation (paper's symbols): n points, normalized image coordinates s_i = (x_i, y_i), depths
Z_i in the camera optical frame (x right, y down, z forward), camera twist v = (ν, ω) in
the same frame. Everything is vectorized over points and over any leading batch axes:
``s`` has shape (..., n, 2), ``z`` shape (..., n), ``L`` shape (..., 2n, 6).
"""

from __future__ import annotations

import numpy as np

from controllers.errors import (
    NonFiniteError,
    NonPositiveDepthError,
    ShapeMismatchError,
    TooFewPointsError,
)

MIN_POINTS = 3


def as_points(s: np.ndarray, name: str = "s", min_points: int = MIN_POINTS) -> np.ndarray:
    """Validate image points of shape (..., n, 2): finite, n ≥ ``min_points``."""
    arr = np.asarray(s, dtype=float)
    if arr.ndim < 2 or arr.shape[-1] != 2:
        raise ShapeMismatchError(f"{name} must have shape (n, 2) (or (..., n, 2)), got {arr.shape}")
    if arr.shape[-2] < min_points:
        raise TooFewPointsError(
            f"{name} has {arr.shape[-2]} points; at least "
            f"{min_points} are needed for L to have rank 6"
        )
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return arr


def as_depths(z: np.ndarray, n: int, name: str = "z") -> np.ndarray:
    """Validate depths of shape (..., n): finite and > 0."""
    arr = np.asarray(z, dtype=float)
    if arr.ndim < 1 or arr.shape[-1] != n:
        raise ShapeMismatchError(
            f"{name} must have {n} depths (one per point), got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    if np.any(arr <= 0.0):
        bad = np.argwhere(arr <= 0.0)[:3].tolist()
        raise NonPositiveDepthError(
            f"{name} must be > 0 (points in front of the camera); Z ≤ 0 at index {bad}"
        )
    return arr


def C_matrix(s: np.ndarray) -> np.ndarray:
    """C(s) (2n×3), the depth-free part of A: rows [−1, 0, x_i] and [0, −1, y_i] (A = D(z)C(s))."""
    s = np.asarray(s, dtype=float)
    n = s.shape[-2]
    C = np.zeros((*s.shape[:-2], n, 2, 3))
    C[..., 0, 0] = -1.0
    C[..., 1, 1] = -1.0
    C[..., 0, 2] = s[..., 0]
    C[..., 1, 2] = s[..., 1]
    return C.reshape(*s.shape[:-2], 2 * n, 3)


def D_matrix(z: np.ndarray) -> np.ndarray:
    """D(z) = diag(1/Z_1, 1/Z_1, …, 1/Z_n, 1/Z_n) (2n×2n)."""
    z = np.asarray(z, dtype=float)
    d = np.repeat(1.0 / z, 2, axis=-1)
    return d[..., :, None] * np.eye(d.shape[-1])


def A_matrix(s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """A(z, s) = D(z) C(s) (2n×3), eq. (3): the translational columns of L."""
    z = np.asarray(z, dtype=float)
    return np.repeat(1.0 / z, 2, axis=-1)[..., :, None] * C_matrix(s)


def B_matrix(s: np.ndarray) -> np.ndarray:
    """B(s) (2n×3), eq. (4): rows [x y, −(1+x²), y] and [1+y², −x y, −x]."""
    s = np.asarray(s, dtype=float)
    return interaction_matrix_unchecked(s, np.ones(s.shape[:-1]))[..., 3:]


def _monomial_map() -> np.ndarray:
    """W (9×12): the two rows of L for one point (eqs. 3–4) as linear maps of the monomials
    (1/Z, x/Z, y/Z, xy, x², y², x, y, 1)."""
    W = np.zeros((9, 12))
    # row x: [−1/Z, 0, x/Z, xy, −(1 + x²), y]
    W[0, 0], W[1, 2], W[3, 3], W[4, 4], W[8, 4], W[7, 5] = -1, 1, 1, -1, -1, 1
    # row y: [0, −1/Z, y/Z, 1 + y², −xy, −x]
    W[0, 7], W[2, 8], W[5, 9], W[8, 9], W[3, 10], W[6, 11] = -1, 1, 1, 1, -1, -1
    W.setflags(write=False)
    return W


_W_L = _monomial_map()


def interaction_matrix_unchecked(s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """L(z, s) = [A B] (eqs. 3–4) of inputs already validated (s finite (..., n, 2), z > 0
    (..., n)): the formula itself, as one product of the per-point monomials with a constant
    map, for the servo loop's every step."""
    iz = 1.0 / z
    shape = np.broadcast_shapes(s.shape[:-1], iz.shape)
    S = np.empty((*shape, 9))
    S[..., 0] = iz
    S[..., 1:3] = s * iz[..., None]
    S[..., 3] = s[..., 0] * s[..., 1]
    S[..., 4:6] = s * s
    S[..., 6:8] = s
    S[..., 8] = 1.0
    L = S @ _W_L
    return L.reshape(*shape[:-1], 2 * shape[-1], 6)


def interaction_matrix(s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """L(z, s) = [A(z, s)  B(s)] (2n×6), so that ṡ = L(z, s) v (section II-B).

    ``s``: (..., n, 2) normalized coordinates; ``z``: (..., n) depths (> 0); batch axes of
    the two broadcast. Rows are ordered (x_1, y_1, x_2, y_2, …); v = (ν, ω) in the optical frame.
    """
    s = as_points(s)
    return interaction_matrix_unchecked(s, as_depths(z, s.shape[-2]))


def pseudo_inverse(L: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Moore–Penrose pseudo-inverse L⁺ (6×2n) of a full-rank L (2n×6), batched.

    Raises DegenerateLayoutError when L is rank deficient (σ_min/σ_max < ``rcond``): three
    collinear points, or all points at one image location, give such an L.
    """
    from controllers.errors import DegenerateLayoutError

    L = np.asarray(L, dtype=float)
    U, sv, Vt = np.linalg.svd(L, full_matrices=False)
    ratio = sv[..., -1] / sv[..., 0]
    if np.any(~(ratio > rcond)):
        raise DegenerateLayoutError(
            "the interaction matrix is rank deficient (σ_min/σ_max = "
            f"{float(np.min(ratio)):.2e}): points are collinear, coincident or too few distinct"
        )
    return np.swapaxes(Vt, -1, -2) @ (np.swapaxes(U, -1, -2) / sv[..., :, None])


_RANK_DEFICIENT = (
    "the interaction matrix is rank deficient (LᵀL is not well positive definite): "
    "points are collinear, coincident or too few distinct"
)


def least_squares(L: np.ndarray, r: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """L⁺ r for a full-rank L (…, 2n, 6) and r (…, 2n), via the normal equations
    (LᵀL) x = Lᵀr: the same vector as ``pseudo_inverse(L) @ r`` at a fraction of the cost of
    an SVD per call (a 6×6 Cholesky factor and solve), batched.

    Raises DegenerateLayoutError like :func:`pseudo_inverse` when L is rank deficient: the
    Cholesky factor's diagonal ratio estimates σ_min/σ_max of L and must exceed ``rcond``.
    """
    from controllers.errors import DegenerateLayoutError

    if L.ndim == 2:  # one system: the common case of the servo loop, scalars where cheaper
        Lt = L.T
        M = Lt @ L
        try:
            d = np.linalg.cholesky(M).diagonal().tolist()
        except np.linalg.LinAlgError:
            d = [0.0, 1.0]
        if not min(d) > rcond * max(d):
            raise DegenerateLayoutError(_RANK_DEFICIENT)
        return np.linalg.solve(M, Lt @ r)
    Lt = np.swapaxes(L, -1, -2)
    M = Lt @ L
    try:
        c = np.linalg.cholesky(M)
    except np.linalg.LinAlgError:
        c = None
    d = None if c is None else np.diagonal(c, axis1=-2, axis2=-1)
    if d is None or np.any(~(d.min(axis=-1) > rcond * d.max(axis=-1))):
        raise DegenerateLayoutError(_RANK_DEFICIENT)
    return np.linalg.solve(M, (Lt @ r[..., None]))[..., 0]
