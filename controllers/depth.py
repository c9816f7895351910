"""Assumed depth distributions ẑ (the paper's "estimated depth distribution").

Each distribution is a small frozen dataclass with one method,
``assumed_depths(s, z) -> ẑ``: given the normalized image points s (n×2, optical frame) and
the true depths z (n,) it returns the assumed depths ẑ (n,). Distributions that do not use
the true depths (constant, planar, explicit) ignore ``z``; the others model an estimate
derived from them (a mean, a scale error, a bounded per-point error). The same objects
serve the controller at run time (ẑ(t) for the CURRENT interaction matrix) and the analysis
at s = s* (ẑ* for Q = −L̂⁺L).

γ_i = Ẑ_i / Z_i is the ratio of estimated and true depth (section III-A).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.interaction import (
    as_depths,
    as_integer,
    as_points,
    as_real,
    as_real_number,
    check_scale,
)


@runtime_checkable
class DepthDistribution(Protocol):
    """Anything that maps (s, z) to assumed depths ẑ."""

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray: ...

    def describe(self) -> str: ...


def check_seed(seed, name: str = "seed") -> int:
    """A seed of numpy's generators: an integer ≥ 0 (:func:`controllers.interaction.
    as_integer`; never numpy's own error)."""
    return as_integer(seed, name, 0)


def _checked(s: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = as_points(s)
    return s, as_depths(z, s.shape[-2])


@dataclass(frozen=True)
class ExactDepth:
    """ẑ = z: the true depths (γ_i = 1, Q = −I)."""

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        return _checked(s, z)[1].copy()

    def describe(self) -> str:
        return "exact depths"


@dataclass(frozen=True)
class ConstantDepth:
    """ẑ_i = value for every point (e.g. the paper's uniform 0.88 m and 0.91 m guesses)."""

    value: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "value", as_real_number(self.value, "constant depth"))
        if not (math.isfinite(self.value) and self.value > 0):
            raise NonPositiveDepthError(f"constant depth must be finite and > 0, got {self.value}")
        check_scale(self.value, "constant depth", " m")

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        s = as_points(s)
        return np.full(s.shape[:-1], self.value)

    def describe(self) -> str:
        return f"constant {self.value:.4g} m"


@dataclass(frozen=True)
class MeanDepth:
    """ẑ_i = mean(z): every point at the mean of the true depths."""

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        s, z = _checked(s, z)
        return np.broadcast_to(z.mean(axis=-1, keepdims=True), z.shape).copy()

    def describe(self) -> str:
        return "mean of the true depths"


@dataclass(frozen=True)
class ScaledDepth:
    """ẑ = c·z with c > 0: the depth distribution known up to a scalar factor (sec. III-A.2)."""

    scale: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "scale", as_real_number(self.scale, "depth scale"))
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise InvalidInputError(f"depth scale must be finite and > 0, got {self.scale}")
        check_scale(self.scale, "depth scale")

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self.scale * _checked(s, z)[1]

    def describe(self) -> str:
        return f"{self.scale:.4g} × true depths"


def plane_normal(theta: np.ndarray | float, phi: np.ndarray | float) -> np.ndarray:
    """n(θ, φ) = (cos θ sin φ, sin θ sin φ, cos φ) (section IV-A), shape (..., 3)."""
    theta, phi = as_real(theta, "plane angle θ"), as_real(phi, "plane angle φ")
    return np.stack(
        [np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi) + 0 * theta],
        axis=-1,
    )


def planar_depths(s: np.ndarray, normal: np.ndarray, distance: float) -> np.ndarray:
    """Z_i = d / nᵀm_i with m_i = (x_i, y_i, 1) (section IV-A), batched over normals (..., 3).

    Returns the raw values, possibly ≤ 0 (a plane that would put a point behind the camera);
    callers decide (the maps mark such normals "discarded").
    """
    s = as_points(s, "s", min_points=1)
    m = np.concatenate([s, np.ones((*s.shape[:-1], 1))], axis=-1)  # (n, 3)
    normal = as_real(normal, "plane normal")
    if normal.ndim < 1 or normal.shape[-1] != 3:
        raise ShapeMismatchError(f"plane normal must be (..., 3), got {normal.shape}")
    distance = as_real(distance, "plane distance")
    with np.errstate(divide="ignore"):
        return distance / (normal @ m.T)


@dataclass(frozen=True)
class PlanarDepth:
    """Ẑ_i = d̂ / n̂ᵀm_i with n̂ = n(θ̂, φ̂) (section IV-A). Only n̂ matters for stability."""

    theta: float
    phi: float
    distance: float = 1.0

    def __post_init__(self) -> None:
        for key in ("theta", "phi", "distance"):
            object.__setattr__(self, key, as_real_number(getattr(self, key), f"plane {key}"))
        if not (math.isfinite(self.theta) and math.isfinite(self.phi)):
            raise InvalidInputError(
                f"plane angles θ̂, φ̂ must be finite, got {self.theta}, {self.phi}"
            )
        if not (math.isfinite(self.distance) and self.distance > 0):
            raise InvalidInputError(f"plane distance d̂ must be finite and > 0, got {self.distance}")
        check_scale(self.distance, "plane distance d̂", " m")

    @property
    def normal(self) -> np.ndarray:
        return plane_normal(self.theta, self.phi)

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        s = as_points(s)
        zh = planar_depths(s, self.normal, self.distance)
        if np.any(~(zh > 0)):
            raise NonPositiveDepthError(
                f"estimated plane n̂ = {np.round(self.normal, 4).tolist()} puts points behind the "
                f"camera (Ẑ = {np.round(zh, 4).tolist()})"
            )
        return zh

    def describe(self) -> str:
        return (
            f"plane n̂(θ̂={math.degrees(self.theta):.1f}°, φ̂={math.degrees(self.phi):.1f}°), "
            f"d̂={self.distance:.3g} m"
        )


@dataclass(frozen=True)
class PerturbedDepth:
    """ẑ_i = (1 + ε_i) z_i with fixed per-point errors |ε_i| ≤ bound (drawn once, seeded)."""

    errors: tuple[float, ...]

    def __post_init__(self) -> None:
        if isinstance(self.errors, str) or not hasattr(self.errors, "__len__"):
            raise InvalidInputError(f"per-point errors must be a sequence, got {self.errors!r}")
        errors = tuple(as_real_number(e, "per-point error") for e in self.errors)
        if not errors:
            raise InvalidInputError("per-point errors: at least one point is needed")
        object.__setattr__(self, "errors", errors)
        if any(not math.isfinite(e) or e <= -1.0 for e in self.errors):
            raise InvalidInputError(f"per-point errors must be finite and > −1, got {self.errors}")
        check_scale(1.0 + np.asarray(self.errors), "per-point depth factor 1 + ε")

    @classmethod
    def draw(cls, n: int, bound: float, seed: int) -> PerturbedDepth:
        """ε_i uniform in [−bound, bound], from ``np.random.default_rng(seed)``."""
        n = as_integer(n, "number of points n", 1)
        seed = check_seed(seed)
        bound = as_real_number(bound, "perturbation bound") + 0.0  # −0.0 is 0
        if not (0.0 <= bound < 1.0):
            raise InvalidInputError(f"perturbation bound must be in [0, 1), got {bound}")
        rng = np.random.default_rng(seed)
        return cls(tuple(float(e) for e in rng.uniform(-bound, bound, size=n)))

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        s, z = _checked(s, z)
        if z.shape[-1] != len(self.errors):
            raise ShapeMismatchError(
                f"{len(self.errors)} per-point errors for {z.shape[-1]} points"
            )
        return z * (1.0 + np.asarray(self.errors))

    def describe(self) -> str:
        return f"per-point errors up to {max(abs(e) for e in self.errors):.3g}"


@dataclass(frozen=True)
class ExplicitDepth:
    """ẑ given point by point (n,)."""

    values: tuple[float, ...] = field()

    def __post_init__(self) -> None:
        if isinstance(self.values, str) or not hasattr(self.values, "__len__"):
            raise InvalidInputError(f"explicit depths must be a sequence, got {self.values!r}")
        values = tuple(as_real_number(v, "explicit depth") for v in self.values)
        if not values:
            raise InvalidInputError("explicit depths: at least one point is needed")
        check_scale(
            as_depths(np.asarray(values), len(values), "explicit depths"), "explicit depth", " m"
        )
        object.__setattr__(self, "values", values)

    def assumed_depths(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        s = as_points(s)
        if s.shape[-2] != len(self.values):
            raise ShapeMismatchError(f"{len(self.values)} explicit depths for {s.shape[-2]} points")
        return np.array(self.values, dtype=float)

    def describe(self) -> str:
        return "explicit " + ", ".join(f"{v:.3g}" for v in self.values) + " m"


# --- the depth-source seam of the servo loop ---------------------------------------------------
@dataclass(frozen=True, eq=False)
class DepthInput:
    """What a depth source may use at one step: the measured normalized points ŝ (n, 2, through
    K̂), the true depths z (n,) (for oracle-style models), the camera twist (6,) the rig planned
    for the last period (zero at the first step), the period Δt (s), the time (s), and
    ``motion``: the camera's measured motion over the last period, T_prev_cur (4×4, the pose of
    the current camera frame in the previous one, from the rig's calibrated poses; identity at
    the first step) — what an estimator from a known motion needs when the arm does not follow
    the planned twist exactly."""

    s_hat: np.ndarray
    z_true: np.ndarray
    twist: np.ndarray
    dt: float
    time: float
    motion: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class DepthState:
    """The assumed depths ẑ (n,) a source gives at one step, with its own state ``memo``."""

    z_hat: np.ndarray
    memo: object = None


@runtime_checkable
class DepthSource(Protocol):
    """Gives ẑ* at s* and ẑ(t) at every step (CURRENT/MEAN L̂). A distribution is a source
    without state; an estimator that updates from the image motion and the known camera motion
    keeps its state in :attr:`DepthState.memo` and fits the same seam."""

    def initial(self, s_hat_star: np.ndarray, z_star: np.ndarray) -> DepthState: ...

    def update(self, state: DepthState, inp: DepthInput) -> DepthState: ...

    def describe(self) -> str: ...


@dataclass(frozen=True)
class DistributionSource:
    """A :class:`DepthDistribution` as a depth source: ẑ = distribution(ŝ, z) at every step."""

    distribution: DepthDistribution

    def initial(self, s_hat_star: np.ndarray, z_star: np.ndarray) -> DepthState:
        return DepthState(self.distribution.assumed_depths(s_hat_star, z_star))

    def update(self, state: DepthState, inp: DepthInput) -> DepthState:
        return DepthState(self.distribution.assumed_depths(inp.s_hat, inp.z_true))

    def describe(self) -> str:
        return self.distribution.describe()


@dataclass(frozen=True)
class CallableSource:
    """A plain callable ``f(s, z) -> ẑ`` (normalized points (n, 2), true depths (n,)) as a
    depth source; its result is validated (n finite depths > 0) at every call."""

    fn: object
    name: str = ""

    def _call(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        name = f"ẑ from {self.describe()}"
        zh = as_real(self.fn(s, z), name)
        if zh.shape not in ((), (1,), z.shape):
            raise ShapeMismatchError(f"{name} has shape {zh.shape}, expected {z.shape} (or one ẑ)")
        zh = as_depths(np.broadcast_to(zh, z.shape), z.shape[-1], name)
        check_scale(zh, name, " m")
        return zh

    def initial(self, s_hat_star: np.ndarray, z_star: np.ndarray) -> DepthState:
        return DepthState(self._call(s_hat_star, z_star))

    def update(self, state: DepthState, inp: DepthInput) -> DepthState:
        return DepthState(self._call(inp.s_hat, inp.z_true))

    def describe(self) -> str:
        return self.name or getattr(self.fn, "__name__", type(self.fn).__name__)


def as_depth_source(model) -> DepthSource:
    """A depth source from a source, a :class:`DepthDistribution` or a plain callable f(s, z)."""
    if isinstance(model, DepthSource):
        return model
    if callable(getattr(model, "assumed_depths", None)):
        if not callable(getattr(model, "describe", None)):
            return CallableSource(model.assumed_depths, type(model).__name__)
        return DistributionSource(model)
    if callable(model):
        return CallableSource(model)
    raise InvalidInputError(
        "a depth model must be a DepthSource, a DepthDistribution (assumed_depths(s, z)) or a "
        f"callable f(s, z) -> ẑ; got {type(model).__name__}"
    )
