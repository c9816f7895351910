"""One run's problem: its points, its depth errors γ and its start pose, from its factors.

What a run is, from its factors and its seed s (draws from ``default_rng([s, 2])`` in this
order: the random layout, the rotation axis, the translation direction, ε (n), the tilt axis):

* the points X (n, 3) in the desired camera frame (m): the base target's, or a random layout
  (pixels uniform in the central 70 % of the image, depths U(0.85, 1.15) × the base's mean
  depth, redrawn until the points are ≥ 20 px apart and L(s*, z) is well conditioned: at most
  1000 draws, a run without a layout is ``law_undefined``; at load, a layout size found in
  fewer than 5 % of the draws is refused);
* γ = ẑ/Z per point (ẑ* = γ z*; CURRENT / MEAN use ẑ(t) = γ ⊙ Z(t)): ``uniform`` 1 + ε_i,
  ε_i ~ U(−ρ, ρ); ``planar``: Ẑ_i = d/(n̂ᵀm_i) for the best-fit plane (n, d) of the true
  points with n̂ = n turned by α about a random axis ⊥ n (§IV-A); ``scale`` 1 + c; ``base``
  the base scenario's ẑ*/z*;
* the start pose in the desired frame: R0 = Rz(roll) · R(axis, rotation) · R_base and
  t0 = t_base + translation · direction + (0, 0, (1 − distance_ratio) · z̄).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.depth import as_depth_source
from controllers.errors import ConfigurationError
from controllers.interaction import interaction_matrix
from controllers.lie import invert, make_transform, se3_exp
from scenarios.study.spec import StudySpec


@dataclass(frozen=True, eq=False)
class Problem:
    """One run's geometry: points X (n, 3) in the desired camera frame, γ = ẑ/Z (n,), the
    start pose T0 (4×4, desired frame); ``invalid``: why the run cannot start (else None)."""

    X: np.ndarray
    gamma: np.ndarray
    T0: np.ndarray
    invalid: str | None = None


def base_points(spec: StudySpec) -> np.ndarray:
    """The base target's points (n, 3) in the desired camera frame (m)."""
    scn = spec.base
    return scn.target.points_in(invert(scn.T_world_cam_star) @ scn.T_world_target)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return se3_exp(np.concatenate([np.zeros(3), angle * axis]))[:3, :3]


def _unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


#: the draws a run makes to find its random layout (the share of draws that succeed is checked
#: at load: :mod:`scenarios.study.probe`)
LAYOUT_DRAWS = 1000
#: the smallest distance between two points of a random layout (px)
LAYOUT_MIN_PX = 20.0


def draw_layout(spec: StudySpec, n: int, rng: np.random.Generator) -> tuple[np.ndarray, bool]:
    """One draw of n points (n, 3) in the desired camera frame, and whether it is a layout (≥
    LAYOUT_MIN_PX apart, L(s*, z) well conditioned)."""
    cam = spec.base.camera
    K = cam.intrinsics.K
    zbar = float(base_points(spec)[:, 2].mean())
    px = np.c_[rng.uniform(0.15, 0.85, n) * cam.width, rng.uniform(0.15, 0.85, n) * cam.height]
    Z = zbar * rng.uniform(0.85, 1.15, n)
    d = np.linalg.norm(px[:, None] - px[None], axis=-1) + 1e9 * np.eye(n)
    m = np.c_[(px - K[:2, 2]) / np.diag(K)[:2], np.ones(n)]
    ok = d.min() >= LAYOUT_MIN_PX and np.linalg.cond(interaction_matrix(m[:, :2], Z)) < 1e3
    return Z[:, None] * m, bool(ok)


def random_layout(spec: StudySpec, n: int, rng: np.random.Generator) -> np.ndarray:
    """n points (n, 3) in the desired camera frame (see the module docstring);
    ConfigurationError if no draw of LAYOUT_DRAWS is one."""
    for _ in range(LAYOUT_DRAWS):
        X, ok = draw_layout(spec, n, rng)
        if ok:
            return X
    raise ConfigurationError(f"no well-conditioned layout of {n} points in {LAYOUT_DRAWS} draws")


def problem(spec: StudySpec, row: dict, X_base: np.ndarray) -> Problem:
    """The geometry of one run from its factor values and seed (module docstring)."""
    rng = np.random.default_rng([int(row["seed"]), 2])
    n_layout = int(row["layout_points"])
    invalid = None
    try:
        X = X_base if n_layout == 0 else random_layout(spec, n_layout, rng)
    except ConfigurationError as exc:  # (rare: the share of good draws is checked at load)
        X, invalid = draw_layout(spec, n_layout, rng)[0], str(exc)
    axis, direction = _unit(rng), _unit(rng)
    eps = rng.uniform(-1.0, 1.0, len(X))
    tilt_angle = rng.uniform(0.0, 2.0 * math.pi)
    z = X[:, 2]
    model, mag = row["depth_model"], float(row["depth_error"])
    if model == "uniform":
        gamma = 1.0 + mag * eps
    elif model == "scale":
        gamma = np.full(len(X), 1.0 + mag)
    elif model == "base":
        gamma = base_gamma(spec, X_base) if n_layout == 0 else np.ones(len(X))
    else:
        gamma = planar_gamma(X, math.radians(mag), tilt_angle)
    if not np.all(np.isfinite(gamma) & (gamma > 0)):
        invalid = f"the assumed depths are not all > 0 (γ = {np.round(gamma, 3).tolist()})"
    if invalid is not None:
        gamma = np.ones(len(X))
    scn = spec.base
    R = _rot(np.array([0.0, 0.0, 1.0]), math.radians(float(row["roll_deg"])))
    R = R @ _rot(axis, math.radians(float(row["rotation_deg"])))
    R = R @ _rot(np.asarray(scn.initial_rotation), 1.0)
    t = np.asarray(scn.initial_translation) + 1e-3 * float(row["translation_mm"]) * direction
    t = t + np.array([0.0, 0.0, (1.0 - float(row["distance_ratio"])) * float(z.mean())])
    return Problem(X, gamma, make_transform(R, t), invalid)


def base_gamma(spec: StudySpec, X: np.ndarray) -> np.ndarray:
    """ẑ*/z* of the base scenario's own depth model at the desired pose."""
    z = X[:, 2]
    return as_depth_source(spec.base.depth).initial(X[:, :2] / X[:, 2:], z).z_hat / z


def planar_gamma(X: np.ndarray, alpha: float, azimuth: float) -> np.ndarray:
    """γ_i = Ẑ_i/Z_i with Ẑ_i = d/(n̂ᵀm_i) (§IV-A): (n, d) the least-squares plane of the
    points (1/Z_i = (n/d)ᵀm_i), n̂ = n turned by α about the axis ⊥ n at ``azimuth``."""
    m = X / X[:, 2:3]
    w = np.linalg.lstsq(m, 1.0 / X[:, 2], rcond=None)[0]
    d, normal = 1.0 / np.linalg.norm(w), w / np.linalg.norm(w)
    a = np.cross(normal, [1.0, 0.0, 0.0] if abs(normal[0]) < 0.9 else [0.0, 1.0, 0.0])
    a /= np.linalg.norm(a)
    axis = _rot(normal, azimuth) @ a
    n_hat = _rot(axis, alpha) @ normal
    with np.errstate(divide="ignore"):
        return d / (m @ n_hat) / X[:, 2]
