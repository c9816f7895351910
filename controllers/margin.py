"""The robustness margin ρ* of IBVS to depth-distribution errors, as a certified interval.

Definition (known intrinsics, section III-A). With γ_i = Ẑ_i/Z_i and Â = A(ẑ, s*),
Q11(γ) = −Â^\\ Γ Â = −Σ_i γ_i M_i with M_i = Â_i^\\ Â_i (3×3, rank 2, Σ_i M_i = I): the servo
is locally stable iff Q11 is Hurwitz (eig(Q) = eig(Q11) ∪ {−1, −1, −1}). The margin is

    ρ* = sup { ρ : Q11(γ) is Hurwitz for every γ with |γ_i − 1| ≤ ρ for all i }

(a box in the ratios γ_i; a common scale of γ never changes the verdict). Given the estimate ẑ
only (the true z is unknown), :func:`robustness_margin` returns an interval ρ_lo ≤ ρ* ≤ ρ_up:

* ``paper``: the box bound of the paper's sufficient condition (eq. 11, reference point
  j = argmax μ): over the box |δ_i| = |γ_i/γ_j − 1| ≤ 2ρ/(1 − ρ), so eq. 11 holds for the whole
  box iff ρ < δ̄/(2 + δ̄) with δ̄ = 1/Σ_{i≠j} μ_i (eq. 12).
* ``lower`` (certified): a common quadratic Lyapunov function. For P ≻ 0, if
  F(γ)ᵀP + P F(γ) ≻ 0 with F = −Q11 then every eigenvalue λ of F has Re λ > 0 (v*(FᵀP+PF)v =
  2 Re λ v*Pv), i.e. Q11 is Hurwitz. The left side is *affine* in γ: with γ = 1 + ρu,
  S0 + ρ Σ u_i S_i (S_i = M_iᵀP + P M_i, S0 = Σ S_i), and λ_min of an affine symmetric matrix
  is concave, so its minimum over the box is at one of the 2ⁿ vertices u ∈ {±1}ⁿ: the box is
  certified iff ρ · max_u λ_max(−S0^{−½}(Σ u_i S_i)S0^{−½}) < 1, an exact computation for a
  given P. ρ_lo is the best of P = I, a P improved by a short search on the worst vertices
  (then re-checked on all of them) and the paper's bound (so ρ_lo ≥ paper always; with P = I
  alone it already is: ‖Σ(γ_i − 1)M_i‖ < 1 implies the symmetric test, and the paper's box bound
  is below 1/Σμ_i because μ_j ≤ 1 + Σ_{i≠j} μ_i). Cost: O(2ⁿ⁻¹) symmetric 3×3 eigenproblems per
  P (u and −u give the same λ pair): ≈ 10⁴ for n = 16. Beyond ``MAX_VERTEX_POINTS`` points the
  vertex maximum is replaced by its sound upper bound Σ_i ‖W_i‖ (O(n)).
* ``upper``: the smallest box found, by search, to hold an unstable γ — bisection along
  box directions (the Lyapunov worst vertices, ± coordinate and random sign patterns), then a
  local refinement of the witness's direction. The witness z = ẑ/γ is destabilizing (checked
  by :func:`controllers.stability.routh_hurwitz_stable` on
  :func:`controllers.stability.q11_matrix`) and lies in the box of radius ``upper``. When no
  unstable γ is found below ρ = 1 (γ ∈ (0, 2)), upper = 1 and the witness is None.

Floating point: M_i are taken from :func:`controllers.stability.q11_matrix` by linearity in γ;
the tests check "no z sampled inside the certified box is unstable", vertices included.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controllers.arrays import readonly
from controllers.errors import InvalidInputError, NonFiniteError, ShapeMismatchError
from controllers.interaction import as_depths, as_integer, as_points, as_real
from controllers.stability import q11_matrix, routh_hurwitz_stable, sufficient_condition

#: Up to this many points the Lyapunov test enumerates the 2ⁿ⁻¹ vertex pairs exactly.
MAX_VERTEX_POINTS = 18
#: :func:`vertex_signs` enumerates at most this many points (2²³ sign vectors, ≈ 1.6 GB)
MAX_SIGN_POINTS = 24
#: Largest ρ searched: γ_i = 1 ± ρ must stay > 0.
RHO_CAP = 1.0 - 1e-6


@dataclass(frozen=True, eq=False)
class RobustnessMargin:
    """ρ_lo ≤ ρ* ≤ ρ_up (see the module docstring).

    lower: the certified ρ_lo; paper: the paper's sufficient-condition box bound (≤ lower);
    lyapunov: the quadratic-stability bound alone; upper: the smallest unstable box found;
    witness_z: true depths z (n,) with |ẑ_i/z_i − 1| ≤ upper for which Q11 is not Hurwitz (None
    if no instability was found below ρ = 1); witness_gamma = ẑ/witness_z; method: how ``lower``
    was obtained ("lyapunov-vertices" or "lyapunov-norm-sum" beyond MAX_VERTEX_POINTS).
    """

    lower: float
    upper: float
    paper: float
    lyapunov: float
    witness_z: np.ndarray | None
    witness_gamma: np.ndarray | None
    method: str

    @property
    def ratio(self) -> float:
        """upper / lower: how far the certified bound is from a witnessed instability."""
        return self.upper / self.lower if self.lower > 0 else math.inf

    def certifies(self, bounds) -> bool:
        """Every per-point bound on |ẑ_i/z_i − 1| is below the certified margin."""
        b = as_real(bounds, "bounds")
        return bool(np.all(np.isfinite(b)) and np.all(b < self.lower))

    def to_dict(self) -> dict:
        w = None if self.witness_z is None else self.witness_z.tolist()
        return {
            "lower": self.lower,
            "upper": self.upper,
            "paper": self.paper,
            "lyapunov": self.lyapunov,
            "witness_z": w,
            "method": self.method,
        }


# --- the pieces ---------------------------------------------------------------------------
def point_terms(s_star, z_hat) -> np.ndarray:
    """M_i = Â_i^\\ Â_i (n, 3, 3), so that Q11(γ) = −Σ γ_i M_i (section III-A).

    Read off :func:`controllers.stability.q11_matrix` by its linearity in γ: the true depths
    z = ẑ/γ with γ = 1 + e_i give Q11 + (−M_i)."""
    s = as_points(s_star, "s_star")
    n = s.shape[0]
    z_hat = as_depths(z_hat, n, "z_hat")
    gammas = np.vstack([np.ones(n), 1.0 + np.eye(n)])  # (n + 1, n)
    Q = q11_matrix(s, z_hat / gammas, z_hat)
    return Q[0] - Q[1:]


def paper_box_bound(s_star, z_hat) -> float:
    """ρ_paper = δ̄/(2 + δ̄), δ̄ = 1/Σ_{i≠j} μ_i (eq. 12 over the box |γ_i − 1| ≤ ρ)."""
    d = sufficient_condition(s_star, z_hat, z_hat).delta_bound
    return d / (2.0 + d)


def vertex_signs(n: int) -> np.ndarray:
    """The 2ⁿ⁻¹ sign vectors u ∈ {±1}ⁿ with u_0 = +1 (u and −u give the same test)."""
    n = as_integer(n, "number of points n", 1)
    if n > MAX_SIGN_POINTS:
        raise InvalidInputError(
            f"{n} points have 2^{n - 1} sign vectors: more than memory holds (at most "
            f"{MAX_SIGN_POINTS} points)"
        )
    k = np.arange(2 ** (n - 1))[:, None]
    bits = (k >> np.arange(n - 1)) & 1
    return np.hstack([np.ones((len(k), 1)), 1.0 - 2.0 * bits])


def _finite(a, name: str, ndim: int) -> np.ndarray:
    """``a`` as a finite real array of shape (3, 3) (ndim 2) or (n, 3, 3) (ndim 3)."""
    a = as_real(a, name)
    if a.ndim != ndim or a.shape[-2:] != (3, 3) or a.size == 0:
        raise ShapeMismatchError(f"{name} must have {ndim} axes, (..., 3, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return a


def _whitened(M: np.ndarray, P: np.ndarray) -> np.ndarray:
    """W_i = S0^{−½} S_i S0^{−½} with S_i = M_iᵀP + P M_i (n, 3, 3)."""
    S = np.swapaxes(M, -1, -2) @ P + P @ M
    w, V = np.linalg.eigh(S.sum(axis=0))
    if not w.min() > 0:
        return None
    R = (V / np.sqrt(w)) @ V.T
    return R @ S @ R


def _worst(W: np.ndarray, signs: np.ndarray) -> np.ndarray:
    """max(λ_max, −λ_min) of Σ u_i W_i for each sign vector u (k,)."""
    ev = np.linalg.eigvalsh(np.einsum("ki,iab->kab", signs, W))
    return np.maximum(ev[:, -1], -ev[:, 0])


def lyapunov_bound(M: np.ndarray, P: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """(ρ_L, the worst vertex u) of the quadratic-stability test with P (default I), for the
    point terms M (n, 3, 3) of :func:`point_terms` and a symmetric P ≻ 0 (3, 3)."""
    M = _finite(M, "point terms M", 3)
    n = M.shape[0]
    P = np.eye(3) if P is None else _finite(P, "Lyapunov matrix P", 2)
    W = _whitened(M, P)
    if W is None:
        return 0.0, np.ones(n)
    if n > MAX_VERTEX_POINTS:  # sound: λ_max(Σ u_i W_i) ≤ Σ ‖W_i‖
        norm = float(np.abs(np.linalg.eigvalsh(W)).max(axis=1).sum())
        return min(RHO_CAP, 1.0 / norm) if norm > 0 else RHO_CAP, np.ones(n)
    signs = vertex_signs(n)
    worst = _worst(W, signs)
    k = int(np.argmax(worst))
    top = float(worst[k])
    return (min(RHO_CAP, 1.0 / top) if top > 0 else RHO_CAP), signs[k]


def _improve_P(M: np.ndarray, iterations: int = 40, seed: int = 0) -> np.ndarray:
    """A P ≻ 0 that raises ρ_L on the worst vertices of P = I (random local search on the
    Cholesky factor; the result is re-checked on every vertex by the caller)."""
    n = M.shape[0]
    if n > MAX_VERTEX_POINTS:
        return np.eye(3)
    signs = vertex_signs(n)
    W0 = _whitened(M, np.eye(3))
    active = signs[np.argsort(-_worst(W0, signs))[:64]]
    rng = np.random.default_rng(seed)

    def score(L):
        W = _whitened(M, L @ L.T)
        return math.inf if W is None else float(_worst(W, active).max())

    L, best, step = np.eye(3), score(np.eye(3)), 0.3
    for _ in range(iterations):
        cand = L + step * np.tril(rng.normal(size=(3, 3)))
        sc = score(cand)
        if sc < best:
            L, best = cand, sc
        else:
            step *= 0.85
    return L @ L.T


# --- the upper bound by search -------------------------------------------------------------
def _unstable(s, z_hat, gammas: np.ndarray) -> np.ndarray:
    """Q11(γ) not Hurwitz, for a batch of γ (k, n) > 0."""
    return ~routh_hurwitz_stable(q11_matrix(s, z_hat / gammas, z_hat))


def _first_unstable(s, z_hat, u: np.ndarray, rho_max: float, grid: int = 24, bisect: int = 30):
    """The smallest ρ ≤ rho_max on the ray γ = 1 + ρu found unstable (grid, then bisection), or
    None."""
    rhos = np.linspace(0.0, rho_max, grid + 1)[1:]
    bad = _unstable(s, z_hat, 1.0 + rhos[:, None] * u)
    if not bad.any():
        return None
    k = int(np.argmax(bad))
    lo, hi = (0.0 if k == 0 else rhos[k - 1]), rhos[k]
    for _ in range(bisect):
        mid = 0.5 * (lo + hi)
        if _unstable(s, z_hat, (1.0 + mid * u)[None])[0]:
            hi = mid
        else:
            lo = mid
    return hi


def _search_upper(s, z_hat, directions: np.ndarray, rng, refine: int):
    """(ρ_up, γ witness) from bisection along ``directions`` then local refinement."""
    best, best_u = RHO_CAP, None
    for u in directions:
        r = _first_unstable(s, z_hat, u, best)
        if r is not None and r < best:
            best, best_u = r, u
    if best_u is None:
        return RHO_CAP, None
    n = len(best_u)
    for t in range(refine):  # perturb the direction: flips, shrunk components, noise
        u = best_u.copy()
        i = rng.integers(n)
        if t % 3 == 0:
            u[i] = -u[i]
        elif t % 3 == 1:
            u[i] *= rng.uniform(0.0, 1.0)
        else:
            u = np.clip(u + 0.2 * rng.normal(size=n), -1.0, 1.0)
        m = np.abs(u).max()
        if m == 0:
            continue
        u = u / m
        r = _first_unstable(s, z_hat, u, best, grid=6)
        if r is not None and r < best:
            best, best_u = r, u
    return best, 1.0 + best * best_u


def certified_margin(s_star, z_hat, seed: int = 0) -> tuple[float, float]:
    """(ρ_lo, ρ_paper) alone, without the search for an upper bound (cheap: for a per-step
    certificate). Same ρ_lo as :func:`robustness_margin`."""
    seed = as_integer(seed, "seed", 0)
    s = as_points(s_star, "s_star")
    z_hat = as_depths(z_hat, s.shape[0], "z_hat")
    M = point_terms(s, z_hat)
    paper = paper_box_bound(s, z_hat)
    lyap = max(lyapunov_bound(M)[0], lyapunov_bound(M, _improve_P(M, seed=seed))[0])
    return max(paper, lyap), paper


def robustness_margin(
    s_star, z_hat, *, search_directions: int = 64, refine: int = 60, seed: int = 0
) -> RobustnessMargin:
    """The interval ρ_lo ≤ ρ* ≤ ρ_up around the estimate ẑ (module docstring).

    ``s_star``: (n, 2) normalized desired points; ``z_hat``: (n,) the depths the law uses.
    ``search_directions`` random sign patterns and ``refine`` refinement steps for the upper
    bound (deterministic under ``seed``).
    """
    search_directions = as_integer(search_directions, "search_directions", 0)
    refine = as_integer(refine, "refine", 0)
    seed = as_integer(seed, "seed", 0)
    s = as_points(s_star, "s_star")
    if s.ndim != 2:
        raise InvalidInputError("robustness_margin takes one layout (n, 2)")
    n = s.shape[0]
    z_hat = as_depths(z_hat, n, "z_hat")
    M = point_terms(s, z_hat)
    paper = paper_box_bound(s, z_hat)
    rho_i, u_i = lyapunov_bound(M)
    rho_p, u_p = lyapunov_bound(M, _improve_P(M, seed=seed))
    lyap = max(rho_i, rho_p)
    lower = max(paper, lyap)
    method = "lyapunov-vertices" if n <= MAX_VERTEX_POINTS else "lyapunov-norm-sum"
    rng = np.random.default_rng(seed)
    dirs = [u_i, -u_i, u_p, -u_p, *np.eye(n), *(-np.eye(n))]
    dirs += list(rng.choice([-1.0, 1.0], size=(search_directions, n)))
    upper, gamma = _search_upper(s, z_hat, np.array(dirs), rng, refine)
    if gamma is None:
        return RobustnessMargin(lower, RHO_CAP, paper, lyap, None, None, method)
    return RobustnessMargin(
        lower, upper, paper, lyap, readonly(z_hat / gamma), readonly(gamma), method
    )
