"""Camera conventions and the pinhole model: the one place that defines them.

Frames (used everywhere in the project):

* **optical frame** (a.k.a. camera frame, ``cam``): x right, y down, z forward (the vision
  convention). Image points, depths Z and the IBVS camera twist (v, ω) are expressed here.
* **MuJoCo camera frame** (``mjcam``): x right, y up, looking along −z (the OpenGL
  convention). Rotation from optical to MuJoCo camera frame: ``R_MJCAM_CAM = diag(1, −1, −1)``,
  so ``R_world_cam = R_world_mjcam @ R_MJCAM_CAM``.

Pinhole model, eq. (2) of the paper: p = K m with m = (x, y, 1) the normalized coordinates
and p = (u, v, 1) pixels. For a MuJoCo camera of vertical field of view ``fovy`` and an image
of W×H pixels: f = ½H / tan(½fovy), fx = fy = f, cx = (W − 1)/2, cy = (H − 1)/2 (pixel
centres at integer coordinates, hence the −1: W/2 would be a half-pixel error).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.errors import InvalidInputError, NonFiniteError, ShapeMismatchError
from controllers.interaction import as_integer, as_real, as_real_number, check_scale

#: Rotation of the optical frame (x right, y down, z forward) in the MuJoCo camera frame
#: (x right, y up, looking along −z). It is its own inverse.
R_MJCAM_CAM = np.diag([1.0, -1.0, -1.0])
R_MJCAM_CAM.setflags(write=False)


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics K = [[fx, skew, cx], [0, fy, cy], [0, 0, 1]] (eq. 2), in pixels."""

    fx: float
    fy: float
    cx: float
    cy: float
    skew: float = 0.0

    def __post_init__(self) -> None:
        for key in ("fx", "fy", "cx", "cy", "skew"):
            object.__setattr__(self, key, as_real_number(getattr(self, key), key))
        vals = (self.fx, self.fy, self.cx, self.cy, self.skew)
        if not all(math.isfinite(v) for v in vals):
            raise NonFiniteError(f"intrinsics must be finite, got {vals}")
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError(f"focal lengths must be > 0, got fx={self.fx}, fy={self.fy}")

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> Intrinsics:
        """K of a MuJoCo camera: f = ½H/tan(½fovy), cx = (W−1)/2, cy = (H−1)/2."""
        fovy_deg = as_real_number(fovy_deg, "fovy")
        if not (0.0 < fovy_deg < 180.0):
            raise InvalidInputError(f"fovy must be in (0, 180) degrees, got {fovy_deg}")
        width, height = as_integer(width, "image width (px)"), as_integer(height, "image height")
        if width <= 0 or height <= 0:
            raise InvalidInputError(f"image size must be positive, got {width}x{height}")
        f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
        return cls(fx=f, fy=f, cx=(width - 1) / 2.0, cy=(height - 1) / 2.0)

    @classmethod
    def from_matrix(cls, K: np.ndarray) -> Intrinsics:
        K = as_intrinsics_matrix(K)
        return cls(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2], cy=K[1, 2], skew=K[0, 1])

    @property
    def K(self) -> np.ndarray:
        """The 3×3 matrix K."""
        return np.array([[self.fx, self.skew, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(
        self, fx: float = 1.0, fy: float = 1.0, cx: float = 1.0, cy: float = 1.0
    ) -> Intrinsics:
        """An estimate K̂ with each parameter multiplied by a factor (e.g. 1.1 for +10 %): real,
        finite, > 0 and within :data:`controllers.interaction.MAGNITUDE_RANGE` (a factor of
        1e300 is a unit mistake: IllConditionedError)."""
        f = {}
        for key, v in (("fx", fx), ("fy", fy), ("cx", cx), ("cy", cy)):
            f[key] = as_real_number(v, f"intrinsics factor {key}")
            if not (math.isfinite(f[key]) and f[key] > 0):
                raise InvalidInputError(f"intrinsics factor {key} must be finite and > 0, got {v}")
            check_scale(f[key], f"intrinsics factor {key}")
        return Intrinsics(
            fx=self.fx * f["fx"],
            fy=self.fy * f["fy"],
            cx=self.cx * f["cx"],
            cy=self.cy * f["cy"],
            skew=self.skew,
        )


def as_intrinsics_matrix(K, name: str = "K") -> np.ndarray:
    """Validate a pinhole matrix K (eq. 2): real 3×3, finite, [[fx, s, cx], [0, fy, cy],
    [0, 0, 1]] with fx, fy > 0 (the rules of :class:`Intrinsics`); returns a float copy. The
    one check of every function that takes a K (done once, not in the servo loop)."""
    K = np.array(as_real(K, name))
    if K.shape != (3, 3):
        raise ShapeMismatchError(f"{name} must be 3×3, got shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    if K[1, 0] != 0.0 or not np.allclose(K[2], [0.0, 0.0, 1.0], rtol=0.0, atol=1e-12):
        raise InvalidInputError(
            f"{name} must be upper triangular with last row (0, 0, 1), got {K.tolist()}"
        )
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise InvalidInputError(
            f"{name}: focal lengths must be > 0 px, got fx={K[0, 0]}, fy={K[1, 1]}"
        )
    K[2] = (0.0, 0.0, 1.0)
    return K


def _as_points(points: np.ndarray, name: str) -> np.ndarray:
    p = as_real(points, name)
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ShapeMismatchError(f"{name} must have shape (..., 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return p


def pixels_to_normalized(pixels: np.ndarray, K: np.ndarray) -> np.ndarray:
    """m = K⁻¹ p (eq. 2): pixel points (..., 2) → normalized coordinates (..., 2)."""
    Ab = normalizing_map(K)  # checks K
    with np.errstate(over="ignore", invalid="ignore"):
        m = apply_normalizing_map(_as_points(pixels, "pixels"), Ab)
    return _finite_result(m, "K⁻¹p")


def normalizing_map(K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, b) with m = p A + b for pixel rows p: K⁻¹ of an upper-triangular K as an affine map
    of row vectors (computed once where it is applied every step; K is validated here)."""
    K = as_intrinsics_matrix(K)
    fx, s, cx, fy, cy = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    A = np.array([[1.0 / fx, 0.0], [-s / (fx * fy), 1.0 / fy]])
    return A, np.array([(s * cy / fy - cx) / fx, -cy / fy])


def apply_normalizing_map(p: np.ndarray, Ab: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """m = p A + b (see :func:`normalizing_map`), elementwise over any leading axes."""
    A, b = Ab
    p = as_real(p, "pixels")
    m = p * A[[0, 1], [0, 1]] + b
    if A[1, 0] != 0.0:
        m[..., 0] += A[1, 0] * p[..., 1]
    return m


def normalized_to_pixels(points: np.ndarray, K: np.ndarray) -> np.ndarray:
    """p = K m (eq. 2): normalized coordinates (..., 2) → pixels (..., 2)."""
    K = as_intrinsics_matrix(K)
    with np.errstate(over="ignore", invalid="ignore"):
        p = _apply_K(_as_points(points, "normalized points"), K)
    return _finite_result(p, "K m")


def _finite_result(a: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        from controllers.errors import IllConditionedError

        raise IllConditionedError(f"{name} overflows double precision (check the units)")
    return a


def _apply_K(m: np.ndarray, K: np.ndarray) -> np.ndarray:
    """p = K m for rows m (..., 2): elementwise (a batched 2×2 product costs more)."""
    p = m * K[[0, 1], [0, 1]] + K[:2, 2]
    if K[0, 1] != 0.0:
        p[..., 0] += K[0, 1] * m[..., 1]
    return p


def project(points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (1): 3-D points (..., 3) in the optical frame → (normalized (..., 2), depths Z (...)).

    Points with Z ≤ 0 give non-finite or meaningless coordinates; the caller checks Z.
    """
    X = as_real(points_cam, "points_cam")
    if X.ndim < 1 or X.shape[-1] != 3:
        raise ShapeMismatchError(f"points must have shape (..., 3), got {X.shape}")
    Z = X[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        m = X[..., :2] / Z[..., None]
    return m, Z


def project_to_pixels(points_cam: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (1–2): points (..., 3) in the optical frame → (pixels p = K m (..., 2), depths Z).

    The one projection of the project (worlds, sensors, the batch servo); vectorized over any
    leading axes. Points with Z ≤ 0 give meaningless pixels: :func:`in_image` rejects them.
    """
    m, Z = project(points_cam)
    K = as_real(K, "K")
    if K.shape != (3, 3):
        raise ShapeMismatchError(f"K must be 3×3, got shape {K.shape}")
    with np.errstate(invalid="ignore", over="ignore"):
        return _apply_K(m, K), Z


def in_image(
    pixels: np.ndarray, depths: np.ndarray, width: int, height: int, margin=0.0
) -> np.ndarray:
    """The one rule for "visible": Z > 0 and the pixel at least ``margin`` px inside the image.

    Pixel centres run from 0 to W − 1 (and 0 to H − 1), so a point is visible when
    margin ≤ u ≤ W − 1 − margin and margin ≤ v ≤ H − 1 − margin. ``margin`` (scalar or per
    point, broadcast) is 0 for ideal points and the projected dot radius plus half a pixel for
    drawn dots (a dot cut by the border is not seen). Vectorized: pixels (..., n, 2), depths
    (..., n) → (..., n) bool; NaN pixels are not visible.
    """
    p = as_real(pixels, "pixels")
    if p.ndim < 1 or p.shape[-1] != 2:
        raise ShapeMismatchError(f"pixels must have shape (..., 2), got {p.shape}")
    width, height = as_integer(width, "image width"), as_integer(height, "image height")
    margin = as_real(margin, "margin")
    u, v = p[..., 0], p[..., 1]
    return (
        (as_real(depths, "depths") > 0)
        & (u >= margin)
        & (u <= width - 1 - margin)
        & (v >= margin)
        & (v <= height - 1 - margin)
    )
