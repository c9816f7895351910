"""The IBVS control law (section II-B): e = L̂⁺(s − s*) (task function), v = −λe (eq. 6).

The camera twist v = (ν, ω) is expressed in the camera optical frame (x right, y down,
z forward): ν in m/s, ω in rad/s, for normalized image coordinates s.

Choice of L̂ (ViSP's vocabulary):
  DESIRED  L̂ = L(ẑ*, s*), constant, computed once (the paper's analysis point);
  CURRENT  L̂ = L(ẑ(t), s(t));
  MEAN     L̂ = ½(L(ẑ*, s*) + L(ẑ(t), s(t))).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np

from controllers.arrays import vector_norm
from controllers.errors import (
    ConfigurationError,
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    NonPositiveDepthError,
    ShapeMismatchError,
)
from controllers.interaction import (
    MAGNITUDE_RANGE,
    as_depths,
    as_points,
    as_real,
    as_real_number,
    check_scale,
    checked_pseudo_inverse,
    interaction_matrix,
    interaction_matrix_unchecked,
    least_squares,
    pseudo_inverse,
)


class InteractionChoice(enum.Enum):
    DESIRED = "desired"
    CURRENT = "current"
    MEAN = "mean"

    @classmethod
    def parse(cls, value: str | InteractionChoice) -> InteractionChoice:
        if isinstance(value, cls):
            return value
        try:
            return cls(str(value).lower())
        except ValueError:
            raise ConfigurationError(
                f"unknown interaction matrix {value!r}; choose one of "
                + ", ".join(c.value for c in cls)
            ) from None


@dataclass(frozen=True)
class ConstantGain:
    """λ constant (> 0)."""

    lam: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "lam", as_real_number(self.lam, "gain λ"))
        if not (math.isfinite(self.lam) and self.lam > 0):
            raise InvalidInputError(f"gain λ must be finite and > 0, got {self.lam}")

    def __call__(self, e_norm: float) -> float:
        return self.lam


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP's adaptive gain: λ(x) = (λ0 − λ∞) exp(−λ'0 x / (λ0 − λ∞)) + λ∞, x = ‖e‖.

    λ0 is the gain at x = 0, λ∞ the gain as x → ∞, ``slope`` = λ'0 the slope at x = 0.
    """

    lambda_0: float
    lambda_inf: float
    slope: float

    def __post_init__(self) -> None:
        for key in ("lambda_0", "lambda_inf", "slope"):
            object.__setattr__(self, key, as_real_number(getattr(self, key), f"gain {key}"))
        vals = (self.lambda_0, self.lambda_inf, self.slope)
        if not all(math.isfinite(v) for v in vals) or self.lambda_inf <= 0 or self.slope < 0:
            raise InvalidInputError(f"adaptive gain needs λ∞ > 0, λ'0 ≥ 0, finite; got {vals}")
        if self.lambda_0 < self.lambda_inf:
            raise InvalidInputError(f"adaptive gain needs λ0 ≥ λ∞, got {vals}")

    def __call__(self, e_norm: float) -> float:
        span = self.lambda_0 - self.lambda_inf
        if span == 0.0:
            return self.lambda_0
        return span * math.exp(-self.slope * e_norm / span) + self.lambda_inf


Gain = ConstantGain | AdaptiveGain


def as_gain(gain) -> Gain:
    """A gain object: ConstantGain / AdaptiveGain as given, a positive number as ConstantGain."""
    if isinstance(gain, ConstantGain | AdaptiveGain):
        return gain
    try:
        lam = as_real_number(gain, "gain")
    except InvalidInputError:
        lam = None
    if lam is not None:
        return ConstantGain(lam)
    raise ConfigurationError(
        f"gain must be a number λ > 0, ConstantGain or AdaptiveGain; got {gain!r}"
    )


@dataclass(frozen=True)
class TwistLimit:
    """Saturation that keeps the direction: v is scaled by one factor k ≤ 1 so that
    ‖ν‖ ≤ max_linear (m/s) and ‖ω‖ ≤ max_angular (rad/s)."""

    max_linear: float = math.inf
    max_angular: float = math.inf

    def __post_init__(self) -> None:
        for key in ("max_linear", "max_angular"):
            object.__setattr__(self, key, as_real_number(getattr(self, key), f"twist {key}"))
        if not (self.max_linear > 0 and self.max_angular > 0):
            raise InvalidInputError(
                f"twist limits must be > 0, got {self.max_linear}, {self.max_angular}"
            )

    def apply(self, v: np.ndarray) -> tuple[np.ndarray, float]:
        """(the saturated twist, the factor k ≤ 1) of a finite twist v (6,) = (ν, ω)."""
        v = as_real(v, "twist v")
        if v.shape != (6,):
            raise ShapeMismatchError(f"a twist v has shape (6,), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise NonFiniteError(f"twist v holds NaN or inf: {v}")
        return self.saturate(v)

    def saturate(self, v: np.ndarray) -> tuple[np.ndarray, float]:
        """:meth:`apply` of a twist already known finite (6,) (the law's every step). The norms
        are computed without overflow (:func:`controllers.arrays.vector_norm`), so a huge twist
        is scaled down in its direction, never squared into inf and zeroed; a twist whose norm
        itself exceeds double precision is an IllConditionedError."""
        if self.max_linear == math.inf and self.max_angular == math.inf:
            return v, 1.0
        nl, na = vector_norm(v[:3]), vector_norm(v[3:])
        if math.isinf(nl) or math.isinf(na):
            raise IllConditionedError(
                f"the twist's norm overflows double precision (largest entry "
                f"{float(np.max(np.abs(v))):.3g}): a gain or an error in the wrong units?"
            )
        k = min(
            1.0, self.max_linear / nl if nl > 0 else 1.0, self.max_angular / na if na > 0 else 1.0
        )
        return (v * k if k < 1.0 else v), k


@dataclass(frozen=True)
class IBVSCommand:
    """One evaluation of the law: v (6,) camera twist (optical frame), e (6,) task function,
    error s − s* (2n,), λ used, and the saturation factor (1: not saturated)."""

    v: np.ndarray
    e: np.ndarray
    error: np.ndarray
    lam: float
    saturation: float


@dataclass(frozen=True)
class IBVSLaw:
    """v = −λ L̂⁺(s − s*) (eq. 6) for desired points s* (n×2 normalized) and assumed desired
    depths ẑ* (n,). L̂⁺ of the DESIRED choice is computed once, at construction."""

    s_star: np.ndarray
    z_hat_star: np.ndarray
    choice: InteractionChoice = InteractionChoice.DESIRED
    gain: Gain = field(default_factory=lambda: ConstantGain(0.5))
    limit: TwistLimit = field(default_factory=TwistLimit)
    L_star: np.ndarray = field(init=False, repr=False)
    L_star_pinv: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s_star = np.array(as_points(self.s_star, "s_star"))
        z_hat_star = np.array(as_depths(self.z_hat_star, s_star.shape[0], "z_hat_star"))
        if s_star.ndim != 2:
            raise ShapeMismatchError(f"s_star must be (n, 2), got {s_star.shape}")
        check_scale(z_hat_star, "assumed desired depth ẑ*", " m")
        object.__setattr__(self, "choice", InteractionChoice.parse(self.choice))
        object.__setattr__(self, "gain", as_gain(self.gain))
        if not isinstance(self.limit, TwistLimit):
            raise ConfigurationError(f"limit must be a TwistLimit, got {self.limit!r}")
        L_star = interaction_matrix(s_star, z_hat_star)
        pinv = checked_pseudo_inverse(s_star, z_hat_star)  # names collinear vs. magnitudes
        for name, a in (
            ("s_star", s_star),
            ("z_hat_star", z_hat_star),
            ("L_star", L_star),
            ("L_star_pinv", pinv),
        ):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_points(self) -> int:
        return self.s_star.shape[0]

    def interaction_pinv(self, s: np.ndarray, z_hat: np.ndarray | None) -> np.ndarray:
        """L̂⁺ for the current points s and assumed current depths ẑ (unused for DESIRED)."""
        if self.choice is InteractionChoice.DESIRED:
            return self.L_star_pinv
        return pseudo_inverse(self._interaction(as_points(s, "s"), z_hat))

    def _interaction(self, s: np.ndarray, z_hat: np.ndarray | None) -> np.ndarray:
        """L̂ of CURRENT (L(ẑ(t), s(t))) or MEAN (½(L(ẑ*, s*) + L(ẑ(t), s(t))))."""
        if z_hat is None:
            raise InvalidInputError(f"the {self.choice.value} interaction matrix needs ẑ(t)")
        z = as_real(z_hat, "ẑ(t)")
        if z.shape != (self.n_points,):
            raise ShapeMismatchError(f"ẑ(t) has shape {z.shape}, expected ({self.n_points},)")
        z_min, z_max = z.min(), z.max()
        if not z_min > 0.0 or not np.isfinite(z_max):
            raise NonPositiveDepthError(f"assumed depths ẑ(t) must be finite and > 0, got {z}")
        if not (MAGNITUDE_RANGE[0] <= z_min and z_max <= MAGNITUDE_RANGE[1]):
            check_scale(z, "assumed depth ẑ(t)", " m")
        L_cur = interaction_matrix_unchecked(s, z)
        return L_cur if self.choice is InteractionChoice.CURRENT else 0.5 * (self.L_star + L_cur)

    def compute(self, s: np.ndarray, z_hat: np.ndarray | None = None) -> IBVSCommand:
        """The twist for current normalized points s (n×2) and assumed depths ẑ(t) (n,).

        DESIRED: e = L̂*⁺(s − s*) with L̂*⁺ computed once; CURRENT / MEAN: e = L̂⁺(s − s*) by
        the normal equations (:func:`controllers.interaction.least_squares`, the same vector
        as the pseudo-inverse). Raises DegenerateLayoutError for a rank-deficient L̂ and
        NonPositiveDepthError for ẑ ≤ 0.
        """
        s = as_real(s, "s")
        if s.shape != self.s_star.shape:
            raise ShapeMismatchError(f"s has shape {s.shape}, s* has {self.s_star.shape}")
        error = (s - self.s_star).reshape(-1)
        if not np.isfinite(error).all():
            raise NonFiniteError("s holds NaN or inf")
        if self.choice is InteractionChoice.DESIRED:
            e = self.L_star_pinv @ error
        else:
            e = least_squares(self._interaction(s, z_hat), error)
        lam = float(self.gain(vector_norm(e)))
        if not math.isfinite(lam * float(np.max(np.abs(e)))):  # Python floats: inf, no warning
            raise IllConditionedError(
                f"the twist −λe overflows double precision (λ = {lam:.3g}, ‖e‖ = "
                f"{vector_norm(e):.3g}): a gain or an error in the wrong units?"
            )
        v, k = self.limit.saturate(-lam * e)
        return IBVSCommand(v=v, e=e, error=error, lam=lam, saturation=k)


@dataclass(frozen=True)
class LawConfig:
    """The law without its desired features: the choice of L̂, the gain λ (a number is a
    constant gain) and the twist saturation. :meth:`at` gives the law at (ŝ*, ẑ*)."""

    choice: InteractionChoice = InteractionChoice.DESIRED
    gain: Gain = field(default_factory=lambda: ConstantGain(0.5))
    limit: TwistLimit = field(default_factory=TwistLimit)

    def __post_init__(self) -> None:
        object.__setattr__(self, "choice", InteractionChoice.parse(self.choice))
        object.__setattr__(self, "gain", as_gain(self.gain))
        if not isinstance(self.limit, TwistLimit):
            raise ConfigurationError(f"limit must be a TwistLimit, got {self.limit!r}")

    def at(self, s_star: np.ndarray, z_hat_star: np.ndarray) -> IBVSLaw:
        return IBVSLaw(s_star, z_hat_star, self.choice, self.gain, self.limit)
