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
    """``x`` as a float array; anything that is not an array of real numbers is an
    InvalidInputError naming ``name``: complex values (never silently truncated to their real
    part), strings (numeric ones too: "1" is text, not a number), booleans, None, mappings,
    ragged nestings and objects — never numpy's own exception. The one converter of every
    array input of ``controllers/``."""
    if isinstance(x, np.ndarray):
        arr = x
    else:
        if isinstance(x, str | bytes):
            raise InvalidInputError(f"{name} must be an array of real numbers, got the text {x!r}")
        try:
            arr = np.asarray(x)
        except (TypeError, ValueError):  # ragged nestings, objects numpy cannot lay out
            raise InvalidInputError(
                f"{name} must be an array of real numbers, got a ragged or unreadable "
                f"{type(x).__name__}"
            ) from None
    kind = arr.dtype.kind
    if kind in "iuf":
        return np.asarray(arr, dtype=float)
    if kind == "c":
        raise InvalidInputError(f"{name} must be real, got complex values")
    if kind == "O" and all(_is_real(v) for v in arr.flat):
        return np.asarray(arr, dtype=float)
    what = {"b": "booleans", "U": "text", "S": "text", "O": "objects"}.get(kind, arr.dtype.name)
    raise InvalidInputError(f"{name} must be an array of real numbers, got {what}")


def _is_real(v) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool | np.bool_)


def as_real_number(v, name: str) -> float:
    """One real number (a Python or numpy int or float, or a 0-d real array; not a bool, a
    string, None, a complex or a longer array) as a float, else an InvalidInputError naming
    ``name``. The scalar twin of :func:`as_real`, for the validators of scalar parameters."""
    if isinstance(v, np.ndarray) and v.ndim == 0 and v.dtype.kind in "iuf":
        return float(v)
    if not _is_real(v):
        raise InvalidInputError(f"{name} must be a real number, got {v!r}")
    return float(v)


def as_integer(v, name: str, minimum: int | None = None) -> int:
    """One integer (a Python or numpy int; not a bool, not a float — 2.0, 1.5 and NaN are not
    counts —, not a string) ≥ ``minimum`` when given, else an InvalidInputError naming
    ``name``. The converter of every count, budget, index and seed of ``controllers/``."""
    if isinstance(v, bool | np.bool_) or not isinstance(v, numbers.Integral):
        raise InvalidInputError(f"{name} must be an integer, got {v!r}")
    if minimum is not None and v < minimum:
        raise InvalidInputError(f"{name} must be an integer ≥ {minimum}, got {v!r}")
    return int(v)


def as_integers(x, name: str, minimum: int | None = None) -> np.ndarray:
    """An array of integers (int64; not floats, not booleans, not text) all ≥ ``minimum``
    when given, else an InvalidInputError naming ``name``: the array twin of
    :func:`as_integer` (seeds of a batch)."""
    try:
        a = x if isinstance(x, np.ndarray) else np.asarray(x)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be an array of integers, got {x!r}") from None
    if a.dtype.kind not in "iu" or (a.dtype.kind == "u" and a.dtype.itemsize >= 8):
        raise InvalidInputError(f"{name} must be an array of integers, got {a.dtype.name}")
    if minimum is not None and a.size and int(a.min()) < minimum:
        raise InvalidInputError(f"{name} must be integers ≥ {minimum}, got {a.min()}")
    return a.astype(np.int64)


#: depths (m) and unit-free scale factors (a depth scale, an intrinsics factor) the law and the
#: models accept: beyond them the interaction matrix loses its meaning in double precision
MAGNITUDE_RANGE = (1e-9, 1e9)


def check_scale(x, name: str, unit: str = "") -> None:
    """Refuse (IllConditionedError naming the magnitude) a depth or scale factor ``x`` (a number
    or an array of them, positive) outside :data:`MAGNITUDE_RANGE`: a value of 1e300 or 1e-300
    m is a unit mistake, and the maths would call the layout degenerate."""
    a = np.asarray(x, dtype=float)
    lo, hi = MAGNITUDE_RANGE
    if a.size and not (float(np.min(a)) >= lo and float(np.max(a)) <= hi):
        bad = float(np.min(a)) if not float(np.min(a)) >= lo else float(np.max(a))
        raise IllConditionedError(
            f"{name} = {bad:.3g}{unit} is outside [{lo:g}, {hi:g}]{unit}: no interaction matrix "
            "is meaningful in double precision at that magnitude (check the units)"
        )


def as_index(j, n: int, name: str = "j") -> int:
    """A 0-based index in [0, n): an integer (not a bool, not a float, not a string)."""
    j = as_integer(j, name)
    if not 0 <= j < n:
        raise InvalidInputError(f"{name} must be in [0, {n}), got {j}")
    return j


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
    s = as_points(s, "s", min_points=1)
    n = s.shape[-2]
    C = np.zeros((*s.shape[:-2], n, 2, 3))
    C[..., 0, 0] = -1.0
    C[..., 1, 1] = -1.0
    C[..., 0, 2] = s[..., 0]
    C[..., 1, 2] = s[..., 1]
    return C.reshape(*s.shape[:-2], 2 * n, 3)


def D_matrix(z: np.ndarray) -> np.ndarray:
    """D(z) = diag(1/Z_1, 1/Z_1, …, 1/Z_n, 1/Z_n) (2n×2n)."""
    z = as_real(z, "z")
    d = np.repeat(1.0 / z, 2, axis=-1)
    return d[..., :, None] * np.eye(d.shape[-1])


def A_matrix(s: np.ndarray, z: np.ndarray) -> np.ndarray:
    """A(z, s) = D(z) C(s) (2n×3), eq. (3): the translational columns of L."""
    z = as_real(z, "z")
    return np.repeat(1.0 / z, 2, axis=-1)[..., :, None] * C_matrix(s)


def B_matrix(s: np.ndarray) -> np.ndarray:
    """B(s) (2n×3), eq. (4): rows [x y, −(1+x²), y] and [1+y², −x y, −x]."""
    s = as_points(s, "s", min_points=1)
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
    unit = np.ones(s.shape[:-1])
    if not _full_rank(s, unit):
        if 0.0 < big < 1e-3 and _full_rank(s / big, unit):
            return IllConditionedError(
                f"normalized image coordinates reach only |s| = {big:.3g}: the layout is not "
                "degenerate, its scale is (an intrinsics factor or a unit far off?)"
            )
        return exc if isinstance(exc, InvalidInputError) else DegenerateLayoutError(str(exc))
    return IllConditionedError(
        f"the depths (Z from {float(np.min(z)):.3g} to {float(np.max(z)):.3g}) make L "
        "ill-conditioned although the points are not collinear: depths far from the scale of "
        "the layout (metres with normalized coordinates?)"
    )


def _full_rank(s: np.ndarray, z: np.ndarray) -> bool:
    try:
        pseudo_inverse(interaction_matrix_unchecked(s, z))
    except DegenerateLayoutError:
        return False
    return True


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
    if not 0 < as_real_number(rcond, "rcond") < 1:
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
