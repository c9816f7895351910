"""Local stability of IBVS at s = s* under depth (and intrinsics) errors — section III.

Closed loop (eqs. 7–8): ė = λ Q e with Q = −L̂⁺ L evaluated at s = s*. The servo is locally
asymptotically stable iff every eigenvalue of Q has a negative real part. (In discrete time,
e_{k+1} = (I + λT Q) e_k, the same holds for a small enough λT.)

Inputs (validated once, into an :class:`Equilibrium`):

* ``s_star``: the desired image points s*, (n, 2) **normalized** coordinates (x, y) in the
  optical frame (x right, y down, z forward); ``z``: the true depths Z_i* (n,) at the desired
  pose (m); ``z_hat``: the assumed depths Ẑ_i* (m). :func:`equilibrium` validates them.
* ``p_star``: the desired points in **pixels** (n, 2), with the true and estimated intrinsics
  ``K`` / ``K_hat`` (3×3; ``K_hat`` defaults to ``K``): the true points are s = K⁻¹p, the
  controller sees ŝ = K̂⁻¹p and uses L̂ = L(ẑ, ŝ). :func:`equilibrium_from_pixels` validates
  them.

The functions taking ``s_star, z, z_hat`` validate them and call their ``*_at`` twin, which
takes a validated :class:`Equilibrium` (from either constructor) and checks nothing again:
pixels go ``predict_at(equilibrium_from_pixels(p_star, z, z_hat, K, K_hat))``.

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


def check_depth_ratios(z: np.ndarray, z_hat: np.ndarray) -> None:
    """Refuse (IllConditionedError) ẑ/z ratios γ outside [1/GAMMA_RANGE, GAMMA_RANGE],
    subnormal or huge depths, and a layout whose depths span more than DEPTH_SPREAD; ``z``,
    ``z_hat`` (..., n) validated depths (m)."""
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


@dataclass(frozen=True, eq=False)
class Equilibrium:
    """The validated inputs of the analysis at the equilibrium s = s* (eqs. 7–8), batched over
    leading axes (which broadcast).

    Attributes (paper's symbols):
      s:     s* (..., n, 2), the true desired points, normalized (K⁻¹p with pixels)
      s_hat: ŝ* (..., n, 2), the points the controller sees (K̂⁻¹p; ``s`` itself when normalized)
      z:     Z* (..., n), the true depths at the desired pose (m)
      z_hat: Ẑ* (..., n), the assumed depths (m)
      H:     the 2×2 block of K̂⁻¹K (ŝ̇ = H ṡ) with pixels, None with normalized points
      intrinsics_known: K̂ = K (to numpy's allclose): Q11 and the sufficient condition apply
    """

    s: np.ndarray
    s_hat: np.ndarray
    z: np.ndarray
    z_hat: np.ndarray
    H: np.ndarray | None
    intrinsics_known: bool


def equilibrium(s_star, z, z_hat) -> Equilibrium:
    """Validate normalized desired points ``s_star`` (..., n, 2) and the true / assumed depths
    ``z``, ``z_hat`` (..., n) (m) into an :class:`Equilibrium` (intrinsics known)."""
    s = check_magnitude(as_points(s_star, "s_star"), "s_star")
    return _with_depths(s, s, None, True, z, z_hat)


def equilibrium_from_pixels(p_star, z, z_hat, K, K_hat=None) -> Equilibrium:
    """Validate desired points in pixels ``p_star`` (..., n, 2), the depths ``z``, ``z_hat``
    (..., n) (m) and the true / estimated intrinsics ``K``, ``K_hat`` (3×3, ``K_hat``
    defaulting to ``K``) into an :class:`Equilibrium`: s = K⁻¹p, ŝ = K̂⁻¹p, H = (K̂⁻¹K)₂ₓ₂."""
    K = as_intrinsics_matrix(K, "K")
    K_est = K if K_hat is None else as_intrinsics_matrix(K_hat, "K_hat")
    p = as_points(p_star, "p_star (pixels)")
    s = check_magnitude(pixels_to_normalized(p, K), "K⁻¹p")
    s_hat = check_magnitude(pixels_to_normalized(p, K_est), "K̂⁻¹p")
    H = (np.linalg.inv(K_est) @ K)[:2, :2]
    known = K_hat is None or bool(np.allclose(K_est, K))
    return _with_depths(s, s_hat, H, known, z, z_hat)


def _with_depths(s, s_hat, H, known, z, z_hat) -> Equilibrium:
    """The Equilibrium of validated points, once the depths are validated against them."""
    n = s.shape[-2]
    z = as_depths(z, n, "z")
    z_hat = as_depths(z_hat, n, "z_hat")
    check_depth_ratios(z, z_hat)
    try:
        np.broadcast_shapes(s.shape[:-1], z.shape, z_hat.shape)
    except ValueError:
        raise ShapeMismatchError(
            f"batch axes of s_star {s.shape}, z {z.shape} and z_hat {z_hat.shape} do not broadcast"
        ) from None
    return Equilibrium(s, s_hat, z, z_hat, H, known)


def closed_loop_matrix(s_star, z, z_hat) -> np.ndarray:
    """Q = −L̂⁺ L at s = s* (eq. 8), 6×6, of normalized ``s_star`` and depths ``z``, ``z_hat``
    (m); see :func:`closed_loop_matrix_at`."""
    return closed_loop_matrix_at(equilibrium(s_star, z, z_hat))


def closed_loop_matrix_at(eq: Equilibrium) -> np.ndarray:
    """Q = −L̂⁺ L at s = s* (eq. 8), 6×6 (its off-diagonal blocks in m/rad and rad/m); with
    K̂ ≠ K, Q = −L̂(ẑ, ŝ)⁺ H L(z, s).

    H is the block-diagonal (2n×2n) matrix of ``eq.H`` (ŝ̇ = H ṡ). Batched over the leading
    axes of ``eq``. Raises DegenerateLayoutError if L̂ is rank deficient.
    """
    Q, c = _scaled_closed_loop(eq)
    Q = Q.copy()
    Q[..., :3, 3:] *= c[..., None]  # undo the unit change: Q = T Q' T⁻¹, T = diag(cI, I)
    Q[..., 3:, :3] /= c[..., None]
    return Q


def _scaled_closed_loop(eq: Equilibrium):
    """(Q', c): Q for the depths divided by c = median ẑ (same eigenvalues, see _scale)."""
    s, n = eq.s, eq.s.shape[-2]
    c = _scale(eq.z_hat)
    L = interaction_matrix_unchecked(s, eq.z / c)
    L_hat_pinv = checked_pseudo_inverse(eq.s_hat, eq.z_hat / c)
    if eq.H is not None:
        L = (L.reshape(*L.shape[:-2], n, 2, 6).swapaxes(-1, -2) @ eq.H.T).swapaxes(-1, -2)
        L = L.reshape(*L.shape[:-3], 2 * n, 6)
    return -L_hat_pinv @ L, c


def closed_loop_eigenvalues(s_star, z, z_hat) -> np.ndarray:
    """The six eigenvalues of Q = −L̂⁺L (eq. 8) of normalized ``s_star`` (n, 2) and the true
    and assumed depths ``z``, ``z_hat`` (n,) (m); see :func:`closed_loop_eigenvalues_at`."""
    return closed_loop_eigenvalues_at(equilibrium(s_star, z, z_hat))


def closed_loop_eigenvalues_at(eq: Equilibrium) -> np.ndarray:
    """The six eigenvalues of Q (eq. 8) at ``eq``, sorted by decreasing real part, batched
    (dimensionless: the closed-loop rates of ė = λQe are λ times them). Stable iff all real
    parts are < 0."""
    eig = np.linalg.eigvals(_scaled_closed_loop(eq)[0])
    order = np.argsort(-eig.real, axis=-1, kind="stable")
    return np.take_along_axis(eig, order, axis=-1)


def q11_matrix(s_star, z, z_hat) -> np.ndarray:
    """Q11 = −Â^\\ Γ Â (section III-A), 3×3, known intrinsics, of normalized ``s_star`` and
    depths ``z``, ``z_hat`` (m); batched over their leading axes.

    Â = A(ẑ, s*) and Â^\\ = the first three rows of L̂⁺ = [A(ẑ, s*) B(s*)]⁺. Since ΓÂ = A(z, s*),
    Q11 = −Â^\\ A(z, s*).
    """
    eq = equilibrium(s_star, z, z_hat)
    return q11_matrix_unchecked(eq.s, eq.z, eq.z_hat)


def q11_matrix_unchecked(s: np.ndarray, z: np.ndarray, z_hat: np.ndarray) -> np.ndarray:
    """Q11 (section III-A) of inputs already validated (s (..., n, 2) normalized, z and ẑ
    (..., n) > 0 in m, ratios checked), computed on depths of order 1 (Q11 is invariant, see
    _scale); raises DegenerateLayoutError if L̂ is rank deficient."""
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
    """μ_i = ‖Â_i^\\ Â_i‖₂ for Â = A(ẑ, s*) (section III-A.2, eq. 11), batched; ``s_star``
    normalized (..., n, 2), ``z_hat`` (..., n) (m); shape (..., n), dimensionless."""
    s = check_magnitude(as_points(s_star, "s_star"), "s_star")
    z_hat = as_depths(z_hat, s.shape[-2], "z_hat")
    check_depth_ratios(z_hat, z_hat)
    return _mu(s, z_hat)


def _mu(s: np.ndarray, z_hat: np.ndarray) -> np.ndarray:
    """μ (..., n) of validated s, ẑ (see sufficient_mu)."""
    return np.linalg.norm(sufficient_blocks_unchecked(s, z_hat), ord=2, axis=(-2, -1))


def sufficient_blocks_unchecked(s: np.ndarray, z_hat: np.ndarray) -> np.ndarray:
    """P_i = Â_i^\\ Â_i (..., n, 3, 3) (section III-A.2) of inputs already validated (s
    (..., n, 2) normalized, ẑ (..., n) > 0 in m, ratios checked): Â_i the 2×3 block of point i
    of Â = A(ẑ, s*), Â_i^\\ its 3×2 block of Â^\\ (the first three rows of L̂⁺). Σ_i P_i = I
    and μ_i = ‖P_i‖₂ (eq. 11); dimensionless (invariant under a common depth unit)."""
    n = s.shape[-2]
    z_hat = z_hat / _scale(z_hat)
    A_hat = A_matrix(s, z_hat)
    A_hat_pinv = checked_pseudo_inverse(s, z_hat)[..., :3, :]
    Ai = A_hat.reshape(*A_hat.shape[:-2], n, 2, 3)
    Aip = np.moveaxis(A_hat_pinv.reshape(*A_hat_pinv.shape[:-2], 3, n, 2), -2, -3)
    return Aip @ Ai


def _psi(gamma: np.ndarray, j: np.ndarray) -> np.ndarray:
    """ψ_i = γ_i/γ_j (section III-A.2), batched: γ (..., n), reference points j (...,)."""
    return gamma / np.take_along_axis(gamma, np.asarray(j)[..., None], axis=-1)


def sufficient_condition(s_star, z, z_hat, j: int | None = None) -> SufficientCondition:
    """The sufficient condition Σ_{i≠j} μ_i|δ_i| < 1 (eq. 11) and the uniform bound (eq. 12).

    ``s_star``: (n, 2) normalized desired points; ``z``, ``z_hat``: (n,) true and assumed
    depths (m). ``j`` (0-based) overrides the reference point (default argmax μ, the paper's
    choice). Valid for known intrinsics only.
    """
    eq = equilibrium(s_star, z, z_hat)
    if eq.s.ndim != 2 or eq.z.ndim != 1 or eq.z_hat.ndim != 1:
        raise ShapeMismatchError(
            "sufficient_condition takes one layout: s_star (n, 2), z and z_hat (n,); got "
            f"{eq.s.shape}, {eq.z.shape}, {eq.z_hat.shape} (use sufficient_mu for batches)"
        )
    if j is not None:
        j = as_index(j, eq.s.shape[0], "reference point j")
    return _sufficient(eq, j)


def _sufficient(eq: Equilibrium, j: int | None) -> SufficientCondition:
    """The sufficient condition of one validated layout (see sufficient_condition)."""
    n = eq.s.shape[0]
    mu = _mu(eq.s, eq.z_hat)
    if j is None:
        j = int(np.argmax(mu))
    gamma = eq.z_hat / eq.z
    psi = _psi(gamma, j)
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


def predict(s_star, z, z_hat) -> StabilityVerdict:
    """Everything the analysis says at s = s* of normalized ``s_star`` (n, 2) and the depths
    ``z``, ``z_hat`` (n,) (m); see :func:`predict_at` (pixels and K, K̂: ``predict_at(
    equilibrium_from_pixels(p_star, z, z_hat, K, K_hat))``)."""
    return predict_at(equilibrium(s_star, z, z_hat))


def predict_at(eq: Equilibrium) -> StabilityVerdict:
    """eig(Q) (eq. 8), Routh–Hurwitz on Q11 (section III-A.1) and the sufficient condition
    (eqs. 11–12) at one validated layout ``eq``; when K̂ ≠ K only the eigenvalues apply."""
    if eq.s.ndim != 2 or eq.z.ndim != 1 or eq.z_hat.ndim != 1:
        raise ShapeMismatchError(
            "predict takes one layout: s_star (n, 2), z and z_hat (n,) (predict_batch for many)"
        )
    eig = readonly(closed_loop_eigenvalues_at(eq), dtype=None)
    if not eq.intrinsics_known:
        return StabilityVerdict(eig, None, None, intrinsics_known=False)
    rh = bool(routh_hurwitz_stable(q11_matrix_unchecked(eq.s, eq.z, eq.z_hat)))
    return StabilityVerdict(eig, rh, _sufficient(eq, None))


@dataclass(frozen=True, eq=False)
class BatchVerdict:
    """:func:`predict` over a batch of layouts (...,): max Re eig(Q) (eq. 8, dimensionless);
    with known intrinsics the Routh–Hurwitz verdict on Q11 (section III-A.1, bool) and the
    sufficient margin Σ_{i≠j} μ_i|δ_i| (eq. 11, j = argmax μ, dimensionless), else None."""

    max_real: np.ndarray
    routh_hurwitz: np.ndarray | None
    margin: np.ndarray | None
    eigenvalues: np.ndarray | None = None  # (..., 6) eigenvalues of Q, by decreasing real part

    @property
    def stable(self) -> np.ndarray:
        """All real parts of eig(Q) < 0 (bool, (...,))."""
        return self.max_real < 0.0


def predict_batch(s_star, z, z_hat) -> BatchVerdict:
    """:func:`predict` of many layouts at once: normalized ``s_star`` (..., n, 2), depths
    ``z``, ``z_hat`` (..., n) (m); see :func:`predict_batch_at`."""
    return predict_batch_at(equilibrium(s_star, z, z_hat))


def predict_batch_at(eq: Equilibrium) -> BatchVerdict:
    """The verdicts of :func:`predict_at` for every layout of a batched ``eq``, vectorized: one
    batched eigen-decomposition of Q (eq. 8), Routh–Hurwitz on the batched Q11 (section
    III-A.1) and the margin of eq. 11 (with the reference j = argmax μ of each layout)."""
    eig = np.linalg.eigvals(_scaled_closed_loop(eq)[0])
    eig = np.take_along_axis(eig, np.argsort(-eig.real, axis=-1, kind="stable"), axis=-1)
    max_real = eig.real[..., 0]
    if not eq.intrinsics_known:
        return BatchVerdict(max_real, None, None, eig)
    rh = routh_hurwitz_stable(q11_matrix_unchecked(eq.s, eq.z, eq.z_hat))
    mu = _mu(eq.s, eq.z_hat)
    delta = _psi(eq.z_hat / eq.z, np.argmax(mu, axis=-1)) - 1.0  # δ_j = 0
    return BatchVerdict(max_real, rh, (mu * np.abs(delta)).sum(axis=-1), eig)


def dominant_share(eq: Equilibrium, s_hat_start: np.ndarray, gain: float, period: float, k):
    """How much of the linearised error the dominant mode carries at iteration k (0…1).

    Near s* the sampled loop is e_{k+1} = A e_k, A = I + λΔt Q (Q of eq. 8 in the task-error
    coordinates e = L̂⁺(ŝ − ŝ*), eq. 6), and s − s* = −L Q⁻¹ e. The start's error
    e_0 = L̂*⁺(ŝ_0 − ŝ*) (``s_hat_start`` (..., n, 2): ŝ at the start pose) is split on the
    eigenvectors of A; the share is ‖s − s*‖ of the modes of largest |α| (a complex pair counts
    as one) over ‖s − s*‖ of all modes, at iteration ``k`` (..., an int array; < 0 gives NaN).
    A rate observed on ‖p − p*‖ is the dominant one only where this share is near 1: a start
    that hardly excites the slowest mode shows the next one first. Batched over leading axes.
    """
    Q = closed_loop_matrix_at(eq)
    L_hat_pinv = checked_pseudo_inverse(eq.s_hat, eq.z_hat)
    ds = (np.asarray(s_hat_start, dtype=float) - eq.s_hat).reshape(*eq.s_hat.shape[:-2], -1)
    e0 = (L_hat_pinv @ ds[..., None])[..., 0]
    alpha, V = np.linalg.eig(np.eye(6) + float(gain) * float(period) * Q)
    c = np.linalg.solve(V, e0[..., None].astype(complex))[..., 0]
    mag = np.abs(alpha)
    top = mag.max(axis=-1, keepdims=True)
    dom = mag >= top * (1.0 - 1e-9)
    k = np.asarray(k)
    kk = np.maximum(k, 0)[..., None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore", under="ignore"):
        scaled = (alpha / top) ** kk  # relative to the dominant |α|^k: no overflow
        M = -interaction_matrix_unchecked(eq.s, eq.z) @ np.linalg.inv(Q)
        modes = M.astype(complex) @ (V * (c * scaled)[..., None, :])  # (..., 2n, 6)
        total = np.linalg.norm(modes.sum(axis=-1).real, axis=-1)
        lead = np.linalg.norm(np.where(dom[..., None, :], modes, 0).sum(axis=-1).real, axis=-1)
        share = lead / total
    return np.where(k >= 0, share, np.nan)
