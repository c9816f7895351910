"""The interaction matrix of image points (section II-B of the paper).

Notation (paper's symbols): n points, normalized image coordinates s_i = (x_i, y_i), depths
Z_i in the camera optical frame (x right, y down, z forward), camera twist v = (ν, ω) in
the same frame. Everything is vectorized over points and over any leading batch axes:
``s`` has shape (..., n, 2), ``z`` shape (..., n), ``L`` shape (..., 2n, 6).
"""

from __future__ import annotations

import numbers

import numpy as np

from controllers.errors import (
    DegenerateLayoutError,
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    NonPositiveDepthError,
    ShapeMismatchError,
    TooFewPointsError,
)

MIN_POINTS = 3
#: normalized coordinates beyond this (a ray 89.99994° off the axis) are refused by the analysis
MAX_NORMALIZED = 1e6


def as_real(x, name: str) -> np.ndarray:
    """``x`` as a float array; a complex, string or object input is an InvalidInputError (never
    silently truncated to its real part, never numpy's own exception). The one converter of
    every validator of the analysis API."""
    arr = np.asarray(x) if not isinstance(x, np.ndarray) else x
    kind = arr.dtype.kind
    if kind == "c":
        raise InvalidInputError(f"{name} must be real, got complex values")
    if kind not in "biuf":
        try:
            arr = np.asarray(arr, dtype=float)
        except (TypeError, ValueError):
            raise InvalidInputError(
                f"{name} must be an array of real numbers, got {type(x).__name__}"
            ) from None
    return np.asarray(arr, dtype=float)


def as_real_number(v, name: str) -> float:
    """One real number (a Python or numpy int or float; not a bool, a string, None or an
    array) as a float, else an InvalidInputError naming ``name``. The scalar twin of
    :func:`as_real`, for the validators of scalar parameters."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Real):
        raise InvalidInputError(f"{name} must be a real number, got {v!r}")
    return float(v)


def as_index(j, n: int, name: str = "j") -> int:
    """A 0-based index in [0, n): an integer (not a bool, not a float, not a string)."""
    if isinstance(j, bool | np.bool_) or not isinstance(j, numbers.Integral):
        raise InvalidInputError(f"{name} must be an integer index, got {j!r}")
    if not 0 <= int(j) < n:
        raise InvalidInputError(f"{name} must be in [0, {n}), got {j}")
    return int(j)


def as_points(s: np.ndarray, name: str = "s", min_points: int = MIN_POINTS) -> np.ndarray:
    """Validate image points of shape (..., n, 2): real, finite, n ≥ ``min_points``."""
    arr = as_real(s, name)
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
    """Validate depths of shape (..., n): real, finite and > 0."""
    arr = as_real(z, name)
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
    z = as_depths(z, s.shape[-2])
    try:
        np.broadcast_shapes(s.shape[:-1], z.shape)
    except ValueError:
        raise ShapeMismatchError(
            f"batch axes of s {s.shape} and z {z.shape} do not broadcast"
        ) from None
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        L = interaction_matrix_unchecked(s, z)
    if not np.all(np.isfinite(L)):
        raise _overflow(s, z)
    return L


def _overflow(s, z) -> IllConditionedError:
    return IllConditionedError(
        f"L(z, s) overflows double precision: |s| up to {float(np.max(np.abs(s))):.3g}, Z from "
        f"{float(np.min(z)):.3g} to {float(np.max(z)):.3g} (check the units: normalized "
        "coordinates and metres)"
    )


def check_magnitude(s: np.ndarray, name: str = "s") -> np.ndarray:
    """Normalized coordinates within ±MAX_NORMALIZED (else IllConditionedError: pixels where
    normalized coordinates are expected?); returns s."""
    if s.size and not float(np.max(np.abs(s))) <= MAX_NORMALIZED:
        raise diagnose_rank(s, np.ones(s.shape[:-1]), None)
    return s


def checked_pseudo_inverse(s: np.ndarray, z: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """L(z, s)⁺ of validated s, z, with the cause named when L is rank deficient: collinear or
    coincident points (DegenerateLayoutError), or magnitudes that make a fine layout
    ill-conditioned (IllConditionedError: pixels given as normalized coordinates, depths in
    other units than the layout)."""
    check_magnitude(s)
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        L = interaction_matrix_unchecked(s, z)
    if not np.all(np.isfinite(L)):
        raise _overflow(s, z)
    try:
        return pseudo_inverse(L, rcond)
    except DegenerateLayoutError as exc:
        raise diagnose_rank(s, z, exc) from None


def diagnose_rank(s: np.ndarray, z: np.ndarray, exc: Exception) -> InvalidInputError:
    """Why L(z, s) is rank deficient: the layout itself, or its magnitudes (see above)."""
    big = float(np.max(np.abs(s)))
    if big > 1e3 or exc is None:
        return IllConditionedError(
            f"normalized image coordinates reach |s| = {big:.3g} (a ray at "
            f"{np.degrees(np.arctan(big)):.5f}° off the optical axis): L is ill-conditioned; "
            "pixels where normalized coordinates are expected? (m = K⁻¹p)"
        )
    try:
        pseudo_inverse(interaction_matrix_unchecked(s, np.ones(s.shape[:-1])))
    except DegenerateLayoutError:
        return exc if isinstance(exc, InvalidInputError) else DegenerateLayoutError(str(exc))
    return IllConditionedError(
        f"the depths (Z from {float(np.min(z)):.3g} to {float(np.max(z)):.3g}) make L "
        "ill-conditioned although the points are not collinear: depths far from the scale of "
        "the layout (metres with normalized coordinates?)"
    )


def pseudo_inverse(L: np.ndarray, rcond: float = 1e-10) -> np.ndarray:
    """Moore–Penrose pseudo-inverse L⁺ (6×2n) of a full-rank L (2n×6), batched.

    Raises DegenerateLayoutError when L is rank deficient (σ_min/σ_max < ``rcond``): three
    collinear points, or all points at one image location, give such an L.
    """
    L = as_real(L, "L")
    if L.ndim < 2 or L.shape[-1] == 0 or L.shape[-2] < L.shape[-1]:
        raise ShapeMismatchError(f"L must be (..., 2n, 6) with 2n ≥ 6, got shape {L.shape}")
    if not np.all(np.isfinite(L)):
        raise NonFiniteError("L holds NaN or inf")
    if not (isinstance(rcond, numbers.Real) and 0 < rcond < 1):
        raise InvalidInputError(f"rcond must be a number in (0, 1), got {rcond!r}")
    U, sv, Vt = np.linalg.svd(L, full_matrices=False)
    with np.errstate(invalid="ignore", divide="ignore"):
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
    Unchecked (the servo loop's hot path): L and r must be finite real arrays of matching
    shapes; :func:`pseudo_inverse` is the checked equivalent.
    """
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
