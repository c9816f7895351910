"""Stability maps over estimated plane normals (section IV-A, Fig. 1) and δ-space regions
(section IV-B, Fig. 2), vectorized.

Planar target: Z_i = d / nᵀm_i (true), Ẑ_i = d̂ / n̂ᵀm_i with n̂ = n(θ̂, φ̂) = (cos θ̂ sin φ̂,
sin θ̂ sin φ̂, cos φ̂). Each (θ̂, φ̂) cell is STABLE (0: every root of Q11 = −Â^\\ΓÂ has a
negative real part, Routh–Hurwitz, section III-A.1), UNSTABLE (1) or DISCARDED (2: some
Ẑ_i ≤ 0). d̂ does not matter (it scales Γ by a positive factor).
"""

from __future__ import annotations

import numpy as np

from controllers.camera import pixels_to_normalized
from controllers.depth import planar_depths, plane_normal
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.interaction import (
    A_matrix,
    as_depths,
    as_points,
    interaction_matrix,
    pseudo_inverse,
)
from controllers.stability import closed_loop_eigenvalues, q11_matrix, routh_hurwitz_stable

STABLE, UNSTABLE, DISCARDED = 0, 1, 2


def _setup(pixels, K, n, d, theta_hat, phi_hat):
    p = as_points(pixels, "pixels")
    if p.ndim != 2:
        raise ShapeMismatchError(f"pixels must be (n, 2), got {p.shape}")
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ShapeMismatchError(f"K must be 3×3, got {K.shape}")
    s = pixels_to_normalized(p, K)
    n = np.asarray(n, dtype=float)
    if n.shape != (3,) or not abs(np.linalg.norm(n) - 1.0) < 1e-3:
        raise InvalidInputError(f"n must be a unit 3-vector, got {n}")
    n = n / np.linalg.norm(n)
    if not (np.isfinite(d) and d > 0):
        raise InvalidInputError(f"plane distance d must be finite and > 0, got {d}")
    z = planar_depths(s, n, d)
    if np.any(~(z > 0)):
        raise NonPositiveDepthError(f"the true plane puts points behind the camera: Z = {z}")
    th = np.asarray(theta_hat, dtype=float)
    ph = np.asarray(phi_hat, dtype=float)
    if th.ndim != 1 or ph.ndim != 1 or th.size == 0 or ph.size == 0:
        raise ShapeMismatchError("theta_hat and phi_hat must be non-empty 1-D grids (radians)")
    normals = plane_normal(th[:, None], ph[None, :])  # (T, P, 3)
    return s, z, normals


def planar_stability_map(pixels, K, n, d, theta_hat, phi_hat, d_hat=None) -> np.ndarray:
    """Int grid (len(theta_hat), len(phi_hat)): 0 stable, 1 unstable, 2 discarded (Fig. 1).

    ``pixels``: (n, 2) desired image points; ``K``: 3×3 intrinsics (known: K̂ = K);
    ``n``: true unit normal, ``d``: true plane distance (m); ``theta_hat``, ``phi_hat``: 1-D
    grids in radians; ``d_hat``: assumed distance (default d; it does not change the map).
    Batched Routh–Hurwitz on Q11 over every valid cell at once (no loop over cells).
    """
    s, z, normals = _setup(pixels, K, n, d, theta_hat, phi_hat)
    d_hat = d if d_hat is None else float(d_hat)
    if not (np.isfinite(d_hat) and d_hat > 0):
        raise InvalidInputError(f"d_hat must be finite and > 0, got {d_hat}")
    z_hat = planar_depths(s, normals, d_hat)  # (T, P, n)
    valid = np.all(z_hat > 0, axis=-1) & np.all(np.isfinite(z_hat), axis=-1)
    out = np.full(valid.shape, DISCARDED, dtype=np.int8)
    if valid.any():
        stable = routh_hurwitz_stable(_q11_normal_equations(s, z, z_hat[valid]))
        out[valid] = np.where(stable, STABLE, UNSTABLE)
    return out


def _q11_normal_equations(s: np.ndarray, z: np.ndarray, z_hat: np.ndarray) -> np.ndarray:
    """Q11 = −Â^\\ A(z, s) (section III-A) for many ẑ (N, n) at once, via the normal equations
    L̂⁺ = (L̂ᵀL̂)⁻¹L̂ᵀ with L̂ = [D(ẑ)C  B]: the per-point products CᵢᵀCᵢ, CᵢᵀBᵢ, BᵢᵀBᵢ are
    precomputed, so each cell costs a weighted sum and one 6×6 solve (same values as
    stability.q11_matrix, which uses an SVD per cell; tested cell for cell)."""
    from controllers.interaction import B_matrix, C_matrix

    n = s.shape[0]
    C = C_matrix(s).reshape(n, 2, 3)
    B = B_matrix(s).reshape(n, 2, 3)
    CC = np.einsum("nki,nkj->nij", C, C)
    CB = np.einsum("nki,nkj->nij", C, B)
    BB = np.einsum("nki,nkj->ij", B, B)
    w = 1.0 / z_hat  # (N, n)
    iz = 1.0 / z
    M = np.empty((w.shape[0], 6, 6))
    M[:, :3, :3] = np.einsum("bn,nij->bij", w * w, CC)
    M[:, :3, 3:] = np.einsum("bn,nij->bij", w, CB)
    M[:, 3:, :3] = np.swapaxes(M[:, :3, 3:], 1, 2)
    M[:, 3:, 3:] = BB
    R = np.empty((w.shape[0], 6, 3))
    R[:, :3] = np.einsum("bn,nij->bij", w * iz, CC)
    R[:, 3:] = np.einsum("n,nji->ij", iz, CB)
    return -np.linalg.solve(M, R)[:, :3]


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
    return {
        "stable": float(np.mean(g == STABLE)),
        "unstable": float(np.mean(g == UNSTABLE)),
        "discarded": float(np.mean(g == DISCARDED)),
    }


def cell_of(theta_hat, phi_hat, theta: float, phi: float) -> tuple[int, int]:
    """Index of the grid cell nearest (θ, φ)."""
    return int(np.argmin(np.abs(np.asarray(theta_hat) - theta))), int(
        np.argmin(np.abs(np.asarray(phi_hat) - phi))
    )


def delta_region_exact(s_star, z_hat, j: int, deltas: np.ndarray) -> np.ndarray:
    """Exact stability of F = −I + E(δ) (section III-A.2) for δ vectors (..., n−1) of the points
    i ≠ j: True where every eigenvalue of Q11 ∝ F has a negative real part (Routh–Hurwitz).

    ψ_i = 1 + δ_i, ψ_j = 1; Γ ∝ diag(ψ) so the true depths are Z_i = Ẑ_i/ψ_i (up to scale).
    """
    s = as_points(s_star, "s_star")
    n = s.shape[0]
    zh = np.asarray(z_hat, dtype=float)
    dl = np.asarray(deltas, dtype=float)
    if dl.shape[-1] != n - 1:
        raise ShapeMismatchError(f"deltas must have n − 1 = {n - 1} components, got {dl.shape}")
    psi = np.insert(1.0 + dl, j, 1.0, axis=-1)
    ok = np.all(psi > 0, axis=-1)
    out = np.zeros(psi.shape[:-1], dtype=bool)
    if ok.any():
        z = zh / psi[ok]
        # Q11 = −Â^\\ A(z, s): batch over the true depths with ẑ fixed
        F = q11_matrix(s, z, np.broadcast_to(zh, z.shape))
        out[ok] = routh_hurwitz_stable(F)
    return out


def sufficient_blocks(s_star, z_hat) -> np.ndarray:
    """P_i = Â_i^\\ Â_i (n, 3, 3), section III-A.2: Â_i the 2×3 block of point i of Â = A(ẑ, s*),
    Â_i^\\ its 3×2 block of Â^\\ (the first three rows of L̂⁺). Σ_i P_i = I and
    μ_i = ‖P_i‖₂ (eq. 11). One layout (n, 2) normalized, ẑ (n,)."""
    s = as_points(s_star, "s_star")
    if s.ndim != 2:
        raise ShapeMismatchError(f"s_star must be one layout (n, 2), got {s.shape}")
    n = s.shape[0]
    zh = as_depths(z_hat, n, "z_hat")
    if zh.ndim != 1:
        raise ShapeMismatchError(f"z_hat must be (n,), got {zh.shape}")
    Ai = A_matrix(s, zh).reshape(n, 2, 3)
    Aip = pseudo_inverse(interaction_matrix(s, zh))[:3].reshape(3, n, 2).transpose(1, 0, 2)
    return Aip @ Ai


def delta_region_linear(s_star, z_hat, j: int, deltas: np.ndarray, physical: bool = True):
    """Exact stability of F(δ) = −I − Σ_{i≠j} δ_i P_i (section III-A.2, F = −I + E(δ)) for δ
    vectors (..., n−1), by Routh–Hurwitz; P_i from :func:`sufficient_blocks` computed once, so
    F is linear in δ (fast on dense grids). Same verdict as :func:`delta_region_exact` where
    ψ_i = 1 + δ_i > 0 (tested). ``physical``: mark δ_i ≤ −1 (ψ_i ≤ 0, a negative depth ratio)
    not stable, as delta_region_exact does; ``physical=False`` evaluates F there too (the
    Bauer–Fike polygon Σ μ_i|δ_i| < 1 of eq. 11 is inside that unrestricted region)."""
    P = sufficient_blocks(s_star, z_hat)
    n = P.shape[0]
    if not 0 <= j < n:
        raise InvalidInputError(f"reference point j must be in [0, {n}), got {j}")
    dl = np.asarray(deltas, dtype=float)
    if dl.shape[-1] != n - 1:
        raise ShapeMismatchError(f"deltas must have n − 1 = {n - 1} components, got {dl.shape}")
    Po = np.delete(P, j, axis=0)
    F = -np.eye(3) - np.einsum("...i,ikl->...kl", dl, Po)
    out = routh_hurwitz_stable(F)
    if physical:
        out &= np.all(dl > -1.0, axis=-1)
    return out
