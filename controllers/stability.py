"""Local stability of IBVS at s = s* under depth (and intrinsics) errors — section III.

Closed loop (eqs. 7–8): ė = λ Q e with Q = −L̂⁺ L evaluated at s = s*. The servo is locally
asymptotically stable iff every eigenvalue of Q has a negative real part. (In discrete time,
e_{k+1} = (I + λT Q) e_k, the same holds for a small enough λT.)

Conventions of every function here:

* ``s_star``: the desired image points, (n, 2) **normalized** coordinates (x, y) in the optical
  frame (x right, y down, z forward) — or **pixels** when ``K`` is given.
* ``z``: the true depths Z_i* (n,) at the desired pose; ``z_hat``: the assumed depths Ẑ_i*.
* ``K`` / ``K_hat``: true and estimated intrinsics (3×3). With ``K`` given, s_star are pixels
  p_i; the true points are s = K⁻¹p, the controller sees ŝ = K̂⁻¹p and uses L̂ = L(ẑ, ŝ).
  ``K_hat`` defaults to ``K`` (intrinsics known).

Known intrinsics (III-A): with Γ = D(z)D⁻¹(ẑ) = diag(γ_i) (γ_i = Ẑ_i/Z_i), Â = A(ẑ, s) and
Â^\\ the first three rows of L̂⁺, Q is block lower triangular with Q11 = −Â^\\ΓÂ and
Q22 = −I, so eig(Q) = eig(Q11) ∪ {−1, −1, −1}. With ψ_i = γ_i/γ_j, F = Q11/γ_j.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.arrays import readonly
from controllers.camera import as_intrinsics_matrix, pixels_to_normalized
from controllers.errors import (
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    ShapeMismatchError,
)
from controllers.interaction import (
    A_matrix,
    as_depths,
    as_index,
    as_points,
    as_real,
    check_magnitude,
    checked_pseudo_inverse,
    interaction_matrix_unchecked,
)

#: ẑ/z ratios γ_i are refused outside [1/GAMMA_RANGE, GAMMA_RANGE]: the eigenvalues of Q ∝ γ
#: would then sit below what a 6×6 eigen-decomposition resolves in double precision.
GAMMA_RANGE = 1e8
#: the largest ratio of the depths of one layout (max Z / min Z) the analysis accepts
DEPTH_SPREAD = 1e12


def _inputs(s_star, z, z_hat):
    s = check_magnitude(as_points(s_star, "s_star"), "s_star")
    n = s.shape[-2]
    z, z_hat = as_depths(z, n, "z"), as_depths(z_hat, n, "z_hat")
    _check_ratios(z, z_hat)
    return s, z, z_hat


def _check_ratios(z, z_hat) -> None:
    """Refuse ẑ/z ratios the analysis cannot resolve, and subnormal or huge depths."""
    tiny, huge = np.finfo(float).tiny, 1.0 / np.finfo(float).tiny
    for name, a in (("z", z), ("z_hat", z_hat)):
        if np.any(a < tiny) or np.any(a > huge):
            raise IllConditionedError(
                f"{name} spans {float(np.min(a)):.3g} to {float(np.max(a)):.3g}: outside the "
                "normal range of double precision (check the units)"
            )
        if a.size and np.any(np.max(a, axis=-1) / DEPTH_SPREAD > np.min(a, axis=-1)):
            raise IllConditionedError(
                f"{name} spans {float(np.min(a)):.3g} to {float(np.max(a)):.3g} within one "
                f"layout (a ratio above {DEPTH_SPREAD:.0e}): L cannot be resolved in double "
                "precision (check the units)"
            )
    with np.errstate(over="ignore", under="ignore"):
        g = z_hat / z
    if np.any(~(g >= 1.0 / GAMMA_RANGE)) or np.any(~(g <= GAMMA_RANGE)):
        raise IllConditionedError(
            f"ẑ/z ratios γ from {float(np.min(g)):.3g} to {float(np.max(g)):.3g} are outside "
            f"[1e-8, 1e8]: the eigenvalues of Q cannot be resolved in double precision "
            "(z and ẑ in different units?)"
        )


def _scale(z_hat) -> np.ndarray:
    """The common depth unit c (..., 1) of a layout: the median of ẑ. Q11, μ and eig(Q) are
    invariant when z and ẑ are divided by the same c (L = [A B] becomes [cA B], a similarity
    of Q), so the analysis runs on depths of order 1 whatever the units."""
    return np.median(z_hat, axis=-1, keepdims=True)


def _with_intrinsics(s_star, K, K_hat):
    """(true normalized s, estimated normalized ŝ, H) for optional K, K̂ (see module doc)."""
    if K is None:
        if K_hat is not None:
            raise InvalidInputError("K_hat given without K: pass the true K as well")
        s = check_magnitude(as_points(s_star, "s_star"), "s_star")
        return s, s, None
    K = as_intrinsics_matrix(K, "K")
    K_hat = K if K_hat is None else as_intrinsics_matrix(K_hat, "K_hat")
    p = as_points(s_star, "s_star (pixels)")
    s = check_magnitude(pixels_to_normalized(p, K), "K⁻¹p")
    s_hat = check_magnitude(pixels_to_normalized(p, K_hat), "K̂⁻¹p")
    H = (np.linalg.inv(K_hat) @ K)[:2, :2]
    return s, s_hat, H


def closed_loop_matrix(s_star, z, z_hat, K=None, K_hat=None) -> np.ndarray:
    """Q = −L̂⁺ L at s = s* (eq. 8), 6×6; with K̂ ≠ K, Q = −L̂(ẑ, ŝ)⁺ H L(z, s).

    H is the block-diagonal (2n×2n) matrix of the 2×2 block of K̂⁻¹K (ŝ̇ = H ṡ). Batched over
    leading axes of ``z_hat``. Raises DegenerateLayoutError if L̂ is rank deficient.
    """
    Q, c = _scaled_closed_loop(s_star, z, z_hat, K, K_hat)
    Q = Q.copy()
    Q[..., :3, 3:] *= c[..., None]  # undo the unit change: Q = T Q' T⁻¹, T = diag(cI, I)
    Q[..., 3:, :3] /= c[..., None]
    return Q


def _scaled_closed_loop(s_star, z, z_hat, K=None, K_hat=None):
    """(Q', c): Q for the depths divided by c = median ẑ (same eigenvalues, see _scale)."""
    s, s_hat, H = _with_intrinsics(s_star, K, K_hat)
    n = s.shape[-2]
    z = as_depths(z, n, "z")
    z_hat = as_depths(z_hat, n, "z_hat")
    _check_ratios(z, z_hat)
    try:
        np.broadcast_shapes(s.shape[:-1], z.shape, z_hat.shape)
    except ValueError:
        raise ShapeMismatchError(
            f"batch axes of s_star {s.shape}, z {z.shape} and z_hat {z_hat.shape} do not "
            "broadcast"
        ) from None
    c = _scale(z_hat)
    zs, zhs = z / c, z_hat / c
    L = interaction_matrix_unchecked(s, zs)
    L_hat_pinv = checked_pseudo_inverse(s_hat, zhs)
    if H is not None:
        L = (L.reshape(*L.shape[:-2], n, 2, 6).swapaxes(-1, -2) @ H.T).swapaxes(-1, -2)
        L = L.reshape(*L.shape[:-3], 2 * n, 6)
    return -L_hat_pinv @ L, c


def closed_loop_eigenvalues(s_star, z, z_hat, K=None, K_hat=None) -> np.ndarray:
    """The six eigenvalues of Q = −L̂⁺L (eq. 8), sorted by decreasing real part.

    ``s_star``: (n, 2) normalized coordinates, or pixels when ``K`` is given; ``z``, ``z_hat``:
    (n,) true and assumed depths at the desired pose; ``K_hat``: estimated intrinsics
    (defaults to ``K``). Stable iff all real parts are < 0.
    """
    eig = np.linalg.eigvals(_scaled_closed_loop(s_star, z, z_hat, K, K_hat)[0])
    order = np.argsort(-eig.real, axis=-1, kind="stable")
    return np.take_along_axis(eig, order, axis=-1)


def q11_matrix(s_star, z, z_hat) -> np.ndarray:
    """Q11 = −Â^\\ Γ Â (section III-A), 3×3, known intrinsics; batched over ``z_hat``'s axes.

    Â = A(ẑ, s*) and Â^\\ = the first three rows of L̂⁺ = [A(ẑ, s*) B(s*)]⁺. Since ΓÂ = A(z, s*),
    Q11 = −Â^\\ A(z, s*).
    """
    s, z, z_hat = _inputs(s_star, z, z_hat)
    return _q11(s, z, z_hat)


def _q11(s, z, z_hat):
    """Q11 of validated inputs, on depths of order 1 (Q11 is invariant, see _scale)."""
    c = _scale(z_hat)
    A_hat_pinv = checked_pseudo_inverse(s, z_hat / c)[..., :3, :]
    return -A_hat_pinv @ A_matrix(s, z / c)


def routh_hurwitz_stable(F: np.ndarray) -> np.ndarray:
    """Routh–Hurwitz test for 3×3 matrices (section III-A.1), batched over leading axes.

    The characteristic polynomial λ³ − tr(F)λ² + ½(tr(F)² − tr(F²))λ − det(F) has all roots
    in the open left half-plane iff
        tr(F) < 0,  tr(F²) − tr(F)² < 0,  det(F) < 0,  tr(F)(tr(F)² − tr(F²)) − 2 det(F) < 0.
    Returns a bool array (True: asymptotically stable). No eigen-decomposition. F is divided
    by its largest entry first (a positive factor moves no root across the imaginary axis), so
    F of any magnitude gets the right verdict; NaN or inf in F is a NonFiniteError.
    """
    F = as_real(F, "F")
    if F.ndim < 2 or F.shape[-2:] != (3, 3):
        raise ShapeMismatchError(f"F must be 3×3 (or (..., 3, 3)), got {F.shape}")
    if not np.all(np.isfinite(F)):
        raise NonFiniteError("F holds NaN or inf: no stability verdict")
    scale = np.max(np.abs(F), axis=(-2, -1), keepdims=True)
    F = F / np.where(scale > 0, scale, 1.0)
    tr = np.trace(F, axis1=-2, axis2=-1)
    tr2 = np.einsum("...ij,...ji->...", F, F)
    det = np.linalg.det(F)
    return (tr < 0) & (tr2 - tr**2 < 0) & (det < 0) & (tr * (tr**2 - tr2) - 2.0 * det < 0)


@dataclass(frozen=True)
class SufficientCondition:
    """The sufficient condition of section III-A.2 (eqs. 10–12), known intrinsics.

    Attributes (paper's symbols; points indexed from 0 here, the paper counts from 1):
      mu:      μ_i = ‖Â_i^\\ Â_i‖₂ (n,), Â_i the 2×3 block of point i, Â_i^\\ its 3×2 block of Â^\\
      j:       the reference point, argmax μ (the best choice, sec. III-A.2)
      gamma:   γ_i = Ẑ_i/Z_i (n,)
      psi:     ψ_i = γ_i/γ_j (n,), ψ_j = 1
      delta:   δ_i = ψ_i − 1 (n,), δ_j = 0
      margin:  Σ_{i≠j} μ_i|δ_i|; the servo is locally stable if margin < 1 (eq. 11)
      delta_bound: 1/Σ_{i≠j} μ_i: stable if every |δ_i| < delta_bound (eq. 12)
      volume_measure: V = Π_{i≠j} μ_i, the paper's measure of the robustness domain
      region_volume:  the volume 2^m/(m!·Π_{i≠j} μ_i) of the polytope Σ μ_i|δ_i| < 1 (m = n−1)
    """

    mu: np.ndarray
    j: int
    gamma: np.ndarray
    psi: np.ndarray
    delta: np.ndarray
    margin: float
    delta_bound: float
    volume_measure: float
    region_volume: float

    @property
    def holds(self) -> bool:
        """Σ_{i≠j} μ_i|δ_i| < 1: stability is guaranteed (eq. 11)."""
        return self.margin < 1.0

    def to_dict(self) -> dict:
        return {
            "mu": self.mu.tolist(),
            "j": self.j,
            "gamma": self.gamma.tolist(),
            "psi": self.psi.tolist(),
            "delta": self.delta.tolist(),
            "margin": self.margin,
            "holds": self.holds,
            "delta_bound": self.delta_bound,
            "volume_measure": self.volume_measure,
            "region_volume": self.region_volume,
        }


def sufficient_mu(s_star, z_hat) -> np.ndarray:
    """μ_i = ‖Â_i^\\ Â_i‖₂ for Â = A(ẑ, s*) (section III-A.2), batched; shape (..., n)."""
    s = check_magnitude(as_points(s_star, "s_star"), "s_star")
    n = s.shape[-2]
    z_hat = as_depths(z_hat, n, "z_hat")
    _check_ratios(z_hat, z_hat)
    z_hat = z_hat / _scale(z_hat)  # μ is invariant under a common depth unit
    A_hat = A_matrix(s, z_hat)
    A_hat_pinv = checked_pseudo_inverse(s, z_hat)[..., :3, :]
    Ai = A_hat.reshape(*A_hat.shape[:-2], n, 2, 3)
    Aip = np.moveaxis(A_hat_pinv.reshape(*A_hat_pinv.shape[:-2], 3, n, 2), -2, -3)
    return np.linalg.norm(Aip @ Ai, ord=2, axis=(-2, -1))


def sufficient_condition(s_star, z, z_hat, j: int | None = None) -> SufficientCondition:
    """The sufficient condition Σ_{i≠j} μ_i|δ_i| < 1 (eq. 11) and the uniform bound (eq. 12).

    ``s_star``: (n, 2) normalized desired points; ``z``, ``z_hat``: (n,) true and assumed
    depths. ``j`` (0-based) overrides the reference point (default argmax μ, the paper's choice).
    Valid for known intrinsics only.
    """
    s, z, z_hat = _inputs(s_star, z, z_hat)
    if s.ndim != 2 or z.ndim != 1 or z_hat.ndim != 1:
        raise ShapeMismatchError(
            "sufficient_condition takes one layout: s_star (n, 2), z and z_hat (n,); got "
            f"{s.shape}, {z.shape}, {z_hat.shape} (use sufficient_mu for batches)"
        )
    n = s.shape[0]
    if j is not None:
        j = as_index(j, n, "reference point j")
    mu = sufficient_mu(s, z_hat)
    if j is None:
        j = int(np.argmax(mu))
    gamma = z_hat / z
    psi = gamma / gamma[j]
    delta = psi - 1.0
    others = np.arange(n) != j
    mu_o = mu[others]
    m = n - 1
    return SufficientCondition(
        mu=readonly(mu),
        j=j,
        gamma=readonly(gamma),
        psi=readonly(psi),
        delta=readonly(delta),
        margin=float(np.sum(mu_o * np.abs(delta[others]))),
        delta_bound=float(1.0 / np.sum(mu_o)),
        volume_measure=float(np.prod(mu_o)),
        region_volume=float(2.0**m / (math.factorial(m) * np.prod(mu_o))),
    )


@dataclass(frozen=True)
class StabilityVerdict:
    """The prediction of the analysis at s = s*, printed and recorded by the scenarios.

    eigenvalues: the six eigenvalues of Q, by decreasing real part; stable: all real parts < 0;
    routh_hurwitz: the verdict of the Routh–Hurwitz test on Q11 (known intrinsics only, else
    None); sufficient: the sufficient condition (known intrinsics only, else None).
    """

    eigenvalues: np.ndarray
    routh_hurwitz: bool | None
    sufficient: SufficientCondition | None
    intrinsics_known: bool = field(default=True)

    @property
    def max_real(self) -> float:
        return float(self.eigenvalues.real.max())

    @property
    def stable(self) -> bool:
        return self.max_real < 0.0

    @property
    def n_unstable(self) -> int:
        return int(np.sum(self.eigenvalues.real >= 0.0))

    def summary(self) -> str:
        eig = ", ".join(
            f"{e.real:+.4f}" + (f"{e.imag:+.4f}j" if abs(e.imag) > 1e-12 else "")
            for e in self.eigenvalues
        )
        lines = [
            f"predicted: {'STABLE' if self.stable else 'UNSTABLE'} "
            f"(max Re eig(Q) = {self.max_real:+.5f}, {self.n_unstable} unstable)",
            f"  eig(Q) = [{eig}]",
        ]
        if self.routh_hurwitz is not None:
            lines.append(
                f"  Routh–Hurwitz on Q11: {'stable' if self.routh_hurwitz else 'unstable'}"
            )
        if self.sufficient is not None:
            sc = self.sufficient
            lines.append(
                f"  sufficient condition: Σμ|δ| = {sc.margin:.4f} "
                f"({'< 1, stability guaranteed' if sc.holds else '≥ 1, not guaranteed'}); "
                f"uniform bound δ < {sc.delta_bound:.4f}, j = {sc.j + 1} (1-based)"
            )
        else:
            lines.append("  sufficient condition: n/a (intrinsics not known: all six eigenvalues)")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        return {
            "stable": self.stable,
            "max_real": self.max_real,
            "n_unstable": self.n_unstable,
            "eigenvalues_real": self.eigenvalues.real.tolist(),
            "eigenvalues_imag": self.eigenvalues.imag.tolist(),
            "routh_hurwitz": self.routh_hurwitz,
            "sufficient": None if self.sufficient is None else self.sufficient.to_dict(),
            "intrinsics_known": self.intrinsics_known,
        }


def predict(s_star, z, z_hat, K=None, K_hat=None) -> StabilityVerdict:
    """Everything the analysis says at s = s*: eig(Q), Routh–Hurwitz and the sufficient margin.

    Arguments as in :func:`closed_loop_eigenvalues`. When K̂ ≠ K only the eigenvalues apply.
    """
    eig = closed_loop_eigenvalues(s_star, z, z_hat, K, K_hat)
    if eig.ndim != 1:
        raise ShapeMismatchError("predict takes one layout: s_star (n, 2), z and z_hat (n,)")
    known = K_hat is None or np.allclose(as_intrinsics_matrix(K_hat, "K_hat"), K)
    if not known:
        return StabilityVerdict(readonly(eig, dtype=None), None, None, intrinsics_known=False)
    s = s_star if K is None else pixels_to_normalized(as_points(s_star), K)
    rh = bool(routh_hurwitz_stable(q11_matrix(s, z, z_hat)))
    return StabilityVerdict(readonly(eig, dtype=None), rh, sufficient_condition(s, z, z_hat))
