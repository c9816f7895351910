"""Stability maps over estimated plane normals (section IV-A, Fig. 1) and δ-space regions
(section IV-B, Fig. 2), vectorized.

Planar target: Z_i = d / nᵀm_i (true), Ẑ_i = d̂ / n̂ᵀm_i with n̂ = n(θ̂, φ̂) = (cos θ̂ sin φ̂,
sin θ̂ sin φ̂, cos φ̂). Each (θ̂, φ̂) cell is STABLE (0: every root of Q11 = −Â^\\ΓÂ has a
negative real part, Routh–Hurwitz, section III-A.1), UNSTABLE (1) or DISCARDED (2: some
Ẑ_i ≤ 0). d̂ does not matter (it scales Γ by a positive factor).
"""

from __future__ import annotations

import math

import numpy as np

from controllers.camera import as_intrinsics_matrix, pixels_to_normalized
from controllers.depth import planar_depths, plane_normal
from controllers.errors import (
    InvalidInputError,
    NonFiniteError,
    NonPositiveDepthError,
    ShapeMismatchError,
)
from controllers.interaction import (
    as_depths,
    as_index,
    as_points,
    as_real,
    as_real_number,
    check_magnitude,
    checked_pseudo_inverse,
)
from controllers.stability import (
    check_depth_ratios,
    closed_loop_eigenvalues,
    q11_matrix_unchecked,
    routh_hurwitz_stable,
    sufficient_blocks_unchecked,
)

STABLE, UNSTABLE, DISCARDED = 0, 1, 2


def _positive_number(v, name: str) -> float:
    """A finite length > 0 (m)."""
    x = as_real_number(v, name)
    if not (math.isfinite(x) and x > 0):
        raise InvalidInputError(f"{name} must be finite and > 0, got {v}")
    return x


def _grid(values, name: str) -> np.ndarray:
    g = as_real(values, name)
    if g.ndim != 1 or g.size == 0:
        raise ShapeMismatchError(f"{name} must be a non-empty 1-D grid (radians), got {g.shape}")
    if not np.all(np.isfinite(g)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return g


def _setup(pixels, K, n, d, theta_hat, phi_hat):
    p = as_points(pixels, "pixels")
    if p.ndim != 2:
        raise ShapeMismatchError(f"pixels must be (n, 2), got {p.shape}")
    s = pixels_to_normalized(p, as_intrinsics_matrix(K))
    n = as_real(n, "n")
    with np.errstate(over="ignore", invalid="ignore"):
        norm = float(np.linalg.norm(n)) if n.shape == (3,) else math.nan
    if not abs(norm - 1.0) < 1e-3:
        raise InvalidInputError(f"n must be a unit 3-vector, got {n}")
    n = n / norm
    d = _positive_number(d, "plane distance d")
    z = planar_depths(s, n, d)
    if np.any(~(z > 0)):
        raise NonPositiveDepthError(f"the true plane puts points behind the camera: Z = {z}")
    check_depth_ratios(z, z)
    # the layout itself must give a full-rank L (as the per-cell reference requires):
    # collinear, coincident or ill-conditioned layouts are refused, not mapped
    checked_pseudo_inverse(s, z / np.median(z))
    th, ph = _grid(theta_hat, "theta_hat"), _grid(phi_hat, "phi_hat")
    normals = plane_normal(th[:, None], ph[None, :])  # (T, P, 3)
    return s, z, normals


def planar_stability_map(pixels, K, n, d, theta_hat, phi_hat, d_hat=None) -> np.ndarray:
    """Int grid (len(theta_hat), len(phi_hat)): 0 stable, 1 unstable, 2 discarded (Fig. 1).

    ``pixels``: (n, 2) desired image points; ``K``: 3×3 intrinsics (known: K̂ = K);
    ``n``: true unit normal, ``d``: true plane distance (m); ``theta_hat``, ``phi_hat``: 1-D
    grids in radians; ``d_hat``: assumed distance (default d; it does not change the map).
    Batched Routh–Hurwitz (section III-A.1) on Q11 for every cell at once, from the
    closed form of :func:`planar_q11_terms` (no loop over cells, no 6×6 solve).
    """
    s, z, normals = _setup(pixels, K, n, d, theta_hat, phi_hat)
    d_hat = float(d) if d_hat is None else _positive_number(d_hat, "d_hat")
    nh = normals.reshape(-1, 3)
    m = np.c_[s, np.ones(len(s))]
    coef = _planar_coefficients(s, z, d_hat)
    out = np.empty(nh.shape[0], dtype=np.int8)
    for a in range(0, nh.shape[0], _CHUNK):  # chunks of cells keep temporaries in cache
        nc = nh[a : a + _CHUNK]
        valid = np.all(nc @ m.T > 0.0, axis=1)  # d̂/Ẑ_i = n̂ᵀm_i: valid iff all > 0
        stable = _rh_minus_adj_s_t(*_planar_terms(coef, nc))
        out[a : a + _CHUNK] = np.where(valid, np.where(stable, STABLE, UNSTABLE), DISCARDED)
    return out.reshape(normals.shape[:2])


_CHUNK = 8192


def planar_q11_terms(s: np.ndarray, z: np.ndarray, normals: np.ndarray, d_hat: float = 1.0):
    """(S, T), entry-first (3, 3, N), with Q11 = −S⁻¹T for estimated normals (N, 3)
    (section III-A, planar case of section IV-A).

    With L̂ = [Â B] (Â = A(ẑ, s), Ẑ_i = d̂/n̂ᵀm_i) and L = [A B], the first three rows of
    L̂⁺ = (L̂ᵀL̂)⁻¹L̂ᵀ times A follow from the normal equations by block elimination of the
    rotation block B̂ᵀB̂ = BᵀB (constant): S = ÂᵀÂ − W BᵀÂ and T = ÂᵀA − W BᵀA with
    W = ÂᵀB (BᵀB)⁻¹ (S is the Schur complement: symmetric positive definite). Since
    1/Ẑ_i = n̂ᵀm_i/d̂ is linear in n̂, ÂᵀÂ = Σ_i (n̂ᵀm_i)² CᵢᵀCᵢ/d̂² is a quadratic form in n̂
    and ÂᵀB, ÂᵀA linear: the per-point sums are precomputed once, so a cell costs O(1) in
    the number of points. Cells with some Ẑ_i ≤ 0 get values too (callers mask them).
    """
    return _planar_terms(_planar_coefficients(s, z, d_hat), normals)


def _planar_coefficients(s: np.ndarray, z: np.ndarray, d_hat: float):
    """The 3×3 coefficients (S_ab (3, 3, 3, 3), T_a (3, 3, 3)) of planar_q11_terms."""
    from controllers.interaction import B_matrix, C_matrix

    n = s.shape[0]
    C = C_matrix(s).reshape(n, 2, 3)
    B = B_matrix(s).reshape(n, 2, 3)
    m = np.c_[s, np.ones(n)]  # (n, 3)
    CC = np.einsum("nki,nkj->nij", C, C).reshape(n, 9)
    CB = np.einsum("nki,nkj->nij", C, B).reshape(n, 9)
    BB = np.einsum("nki,nkj->ij", B, B)
    iz = 1.0 / z
    # ÂᵀÂ = Σ_ab n̂_a n̂_b Σ_i m_ia m_ib CᵢᵀCᵢ / d̂², ÂᵀB = Σ_a n̂_a Σ_i m_ia CᵢᵀBᵢ / d̂,
    # ÂᵀA = Σ_a n̂_a Σ_i m_ia CᵢᵀCᵢ / (Z_i d̂); W is then linear in n̂ and W·BᵀÂ quadratic,
    # so S = Σ_ab n̂_a n̂_b S_ab and T = Σ_a n̂_a T_a with 3×3 coefficients computed here.
    quad = np.einsum("na,nb,nij->abij", m, m, CC.reshape(n, 3, 3)) / d_hat**2
    lin_ab = np.einsum("na,nij->aij", m, CB.reshape(n, 3, 3)) / d_hat
    lin_ra = np.einsum("na,nij->aij", m * iz[:, None], CC.reshape(n, 3, 3)) / d_hat
    Rb = np.einsum("n,nji->ij", iz, CB.reshape(n, 3, 3))  # BᵀA (3, 3), constant
    lin_w = lin_ab @ np.linalg.inv(BB)  # W = Σ_a n̂_a lin_w[a]
    S_ab = quad - np.einsum("aik,bjk->abij", lin_w, lin_ab)  # W (ÂᵀB)ᵀ = Σ n̂_a n̂_b …
    T_a = lin_ra - lin_w @ Rb
    return S_ab, T_a


def _planar_terms(coef, normals: np.ndarray):
    S_ab, T_a = coef

    nT = np.ascontiguousarray(np.asarray(normals, dtype=float).T)  # (3, N)
    N = nT.shape[1]
    nn = (nT[:, None, :] * nT[None, :, :]).reshape(9, N)
    S = (S_ab.reshape(9, 9).T @ nn).reshape(3, 3, N)
    S = 0.5 * (S + np.swapaxes(S, 0, 1))  # exact symmetry of the Schur complement
    T = (T_a.reshape(3, 9).T @ nT).reshape(3, 3, N)
    return S, T


def _mm3(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Products of 3×3 matrices stored entry-first (3, 3, N): C[i, j] = Σ_k A[i, k] B[k, j]."""
    return (
        A[:, 0, None, :] * B[None, 0]
        + A[:, 1, None, :] * B[None, 1]
        + A[:, 2, None, :] * B[None, 2]
    )


def _det3(A: np.ndarray) -> np.ndarray:
    return (
        A[0, 0] * (A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1])
        - A[0, 1] * (A[1, 0] * A[2, 2] - A[1, 2] * A[2, 0])
        + A[0, 2] * (A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0])
    )


def _rh_minus_adj_s_t(S: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Routh–Hurwitz (section III-A.1) on G = −adj(S)·T = det(S)·Q11 (S, T entry-first
    (3, 3, N), det S > 0): the same verdict as on Q11 = −S⁻¹T (a positive factor does not
    move roots across the imaginary axis), with tr G, tr G² and det G = −det(S)² det T from
    entries (no inverse, no eigen-decomposition)."""
    s00, s01, s02 = S[0, 0], S[0, 1], S[0, 2]
    s11, s12, s22 = S[1, 1], S[1, 2], S[2, 2]
    adj = np.empty_like(S)
    adj[0, 0] = s11 * s22 - s12 * s12
    adj[0, 1] = adj[1, 0] = s02 * s12 - s01 * s22
    adj[0, 2] = adj[2, 0] = s01 * s12 - s02 * s11
    adj[1, 1] = s00 * s22 - s02 * s02
    adj[1, 2] = adj[2, 1] = s01 * s02 - s00 * s12
    adj[2, 2] = s00 * s11 - s01 * s01
    G = _mm3(adj, T)
    G *= -1.0
    detS = s00 * adj[0, 0] + s01 * adj[1, 0] + s02 * adj[2, 0]
    tr = G[0, 0] + G[1, 1] + G[2, 2]
    tr2 = (G * np.swapaxes(G, 0, 1)).sum(axis=(0, 1))
    det = -(detS**2) * _det3(T)
    return (tr < 0) & (tr2 - tr**2 < 0) & (det < 0) & (tr * (tr**2 - tr2) - 2.0 * det < 0)


def planar_stability_map_loop(pixels, K, n, d, theta_hat, phi_hat) -> np.ndarray:
    """Reference implementation: one 6×6 eigen-decomposition of Q per cell (slow; for tests
    and the benchmark)."""
    s, z, normals = _setup(pixels, K, n, d, theta_hat, phi_hat)
    out = np.full(normals.shape[:2], DISCARDED, dtype=np.int8)
    for i in range(normals.shape[0]):
        for j in range(normals.shape[1]):
            zh = planar_depths(s, normals[i, j], d)
            if np.all(zh > 0) and np.all(np.isfinite(zh)):
                eig = closed_loop_eigenvalues(s, z, zh)
                out[i, j] = STABLE if eig.real.max() < 0 else UNSTABLE
    return out


def map_fractions(grid: np.ndarray) -> dict[str, float]:
    """Fractions of stable / unstable / discarded cells."""
    g = np.asarray(grid)
    if g.size == 0:
        raise ShapeMismatchError("map_fractions needs a non-empty grid")
    return {
        "stable": float(np.mean(g == STABLE)),
        "unstable": float(np.mean(g == UNSTABLE)),
        "discarded": float(np.mean(g == DISCARDED)),
    }


def cell_of(theta_hat, phi_hat, theta: float, phi: float) -> tuple[int, int]:
    """Index of the grid cell nearest (θ, φ)."""
    th, ph = _grid(theta_hat, "theta_hat"), _grid(phi_hat, "phi_hat")
    t, p = as_real(theta, "theta"), as_real(phi, "phi")
    if t.shape != () or p.shape != () or not (np.isfinite(t) and np.isfinite(p)):
        raise InvalidInputError(f"theta and phi must be finite numbers, got {theta!r}, {phi!r}")
    return int(np.argmin(np.abs(th - t))), int(np.argmin(np.abs(ph - p)))


def delta_region_exact(s_star, z_hat, j: int, deltas: np.ndarray) -> np.ndarray:
    """Exact stability of F = −I + E(δ) (section III-A.2) for δ vectors (..., n−1) of the points
    i ≠ j: True where every eigenvalue of Q11 ∝ F has a negative real part (Routh–Hurwitz).

    ψ_i = 1 + δ_i, ψ_j = 1; Γ ∝ diag(ψ) so the true depths are Z_i = Ẑ_i/ψ_i (up to scale).
    """
    s, zh = _one_layout(s_star, z_hat)
    n = s.shape[0]
    j = as_index(j, n, "reference point j")
    dl = _deltas(deltas, n)
    psi = np.insert(1.0 + dl, j, 1.0, axis=-1)
    ok = np.all(psi > 0, axis=-1)
    out = np.zeros(psi.shape[:-1], dtype=bool)
    if ok.any():
        z = zh / psi[ok]
        # Q11 = −Â^\\ A(z, s): batch over the true depths with ẑ fixed
        with np.errstate(over="ignore", divide="ignore"):
            z = np.minimum(z, 1e300)  # ψ → 0⁺: a point at (practically) infinite true depth
        F = q11_matrix_unchecked(s, z, np.broadcast_to(zh, z.shape))
        out[ok] = routh_hurwitz_stable(F)
    return out


def _deltas(deltas, n: int) -> np.ndarray:
    dl = as_real(deltas, "deltas")
    if dl.ndim < 1 or dl.shape[-1] != n - 1:
        raise ShapeMismatchError(f"deltas must have n − 1 = {n - 1} components, got {dl.shape}")
    if not np.all(np.isfinite(dl)):
        raise NonFiniteError("deltas hold NaN or inf")
    return dl


def sufficient_blocks(s_star, z_hat) -> np.ndarray:
    """P_i = Â_i^\\ Â_i (n, 3, 3), section III-A.2: Â_i the 2×3 block of point i of Â = A(ẑ, s*),
    Â_i^\\ its 3×2 block of Â^\\ (the first three rows of L̂⁺). Σ_i P_i = I and
    μ_i = ‖P_i‖₂ (eq. 11). One layout (n, 2) normalized, ẑ (n,)."""
    return sufficient_blocks_unchecked(*_one_layout(s_star, z_hat))


def _one_layout(s_star, z_hat) -> tuple[np.ndarray, np.ndarray]:
    """Validated (s (n, 2) normalized, ẑ (n,) in m) of one layout, ratios checked."""
    s = check_magnitude(as_points(s_star, "s_star"), "s_star")
    if s.ndim != 2:
        raise ShapeMismatchError(f"s_star must be one layout (n, 2), got {s.shape}")
    zh = as_depths(z_hat, s.shape[0], "z_hat")
    if zh.ndim != 1:
        raise ShapeMismatchError(f"z_hat must be (n,), got {zh.shape}")
    check_depth_ratios(zh, zh)
    return s, zh


def delta_region_linear(s_star, z_hat, j: int, deltas: np.ndarray, physical: bool = True):
    """Exact stability of F(δ) = −I − Σ_{i≠j} δ_i P_i (section III-A.2, F = −I + E(δ)) for δ
    vectors (..., n−1), by Routh–Hurwitz; P_i from :func:`sufficient_blocks` computed once, so
    F is linear in δ (fast on dense grids). Same verdict as :func:`delta_region_exact` where
    ψ_i = 1 + δ_i > 0 (tested). ``physical``: mark δ_i ≤ −1 (ψ_i ≤ 0, a negative depth ratio)
    not stable, as delta_region_exact does; ``physical=False`` evaluates F there too (the
    Bauer–Fike polygon Σ μ_i|δ_i| < 1 of eq. 11 is inside that unrestricted region)."""
    P = sufficient_blocks(s_star, z_hat)
    n = P.shape[0]
    j = as_index(j, n, "reference point j")
    dl = _deltas(deltas, n)
    if not isinstance(physical, bool | np.bool_):
        raise InvalidInputError(f"physical must be True or False, got {physical!r}")
    Po = np.delete(P, j, axis=0)
    F = -np.eye(3) - np.einsum("...i,ikl->...kl", dl, Po)
    out = routh_hurwitz_stable(F)
    if physical:
        out &= np.all(dl > -1.0, axis=-1)
    return out
