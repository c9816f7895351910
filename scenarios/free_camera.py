"""Free-flying camera IBVS simulator (section IV-C of the paper): pure numpy, no MuJoCo.

The paper's own setting, beside the robot: an ideal camera world *and* the IBVS loop that
drives it, so it lives with the other loops in ``scenarios/`` (``sim/`` knows nothing of IBVS).

World frame = the desired camera frame (optical: x right, y down, z forward). The target is
a set of n 3-D points X_i (n, 3) in that frame; at the desired pose they project to s*.
The camera pose T_w_c (4×4) integrates the commanded body twist each iteration (period Δt):

    T_{k+1} = T_k · exp(Δt · v_k^)                      (lie.se3_exp)
    p_k = K m_k,  m_k = projection of T_k⁻¹ X (eq. 1–2), optionally + N(0, σ²) pixel noise
    ŝ_k = K̂⁻¹ p_k                                      (estimated normalized points)
    e_k = L̂⁺ (ŝ_k − ŝ*),  v_k = −λ e_k                  (task function and eq. 6)

with L̂ = L(ẑ*, ŝ*) the DESIRED interaction matrix (constant, computed once: the paper's
analysis point, Q = −L̂⁺L at s = s*) and ŝ* = K̂⁻¹ K s* the desired features as the controller
sees them. The run stops with the outcome monitor (controllers.outcome) fed with the exact
(noise-free) feature error ‖p − p*‖ in pixels, the pose error (‖t‖, ‖θu‖ of T_w_c, i.e. the
camera pose in the desired frame), ‖v‖, min Z and visibility in the W×H image.

:func:`simulate` runs one servo and records every iteration (:class:`FreeCameraRun`);
:func:`simulate_batch` runs B independent servos at once (Monte-Carlo over depths, poses,
noise), vectorized over the batch with numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.camera import Intrinsics, normalized_to_pixels, pixels_to_normalized
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.ibvs import ConstantGain, IBVSLaw
from controllers.interaction import as_depths, interaction_matrix, pseudo_inverse
from controllers.lie import se3_exp, se3_exp_batch, so3_log_batch
from controllers.outcome import (
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeCriteria,
    classify_series,
    update,
)


@dataclass(frozen=True)
class FreeCameraConfig:
    """Loop parameters: gain λ (1/s, eq. 6), iteration period Δt (s), pixel noise σ (px) and
    its seed, the outcome criteria (which hold the iteration budget)."""

    lam: float = 1.0
    dt: float = 0.1
    noise_px: float = 0.0
    seed: int = 0
    criteria: OutcomeCriteria = field(default_factory=OutcomeCriteria)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lam) and self.lam > 0):
            raise InvalidInputError(f"gain λ must be finite and > 0, got {self.lam}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InvalidInputError(f"iteration period Δt must be finite and > 0, got {self.dt}")
        if not (math.isfinite(self.noise_px) and self.noise_px >= 0):
            raise InvalidInputError(f"pixel noise σ must be finite and ≥ 0, got {self.noise_px}")


@dataclass(frozen=True)
class FreeCameraScene:
    """The servo problem: 3-D points X (n, 3) in the desired camera frame (all Z > 0), the
    assumed desired depths ẑ* (n,), true intrinsics K and estimate K̂, image size W×H."""

    points: np.ndarray
    z_hat_star: np.ndarray
    intrinsics: Intrinsics
    width: int
    height: int
    intrinsics_hat: Intrinsics | None = None

    def __post_init__(self) -> None:
        X = np.array(self.points, dtype=float)
        if X.ndim != 2 or X.shape[1] != 3 or X.shape[0] < 3:
            raise ShapeMismatchError(f"points must be (n ≥ 3, 3), got {X.shape}")
        if not np.all(np.isfinite(X)):
            raise InvalidInputError("points hold NaN or inf")
        if np.any(X[:, 2] <= 0):
            raise NonPositiveDepthError("every point must be in front of the desired camera")
        zh = np.array(as_depths(self.z_hat_star, X.shape[0], "z_hat_star"), dtype=float)
        if self.width <= 0 or self.height <= 0:
            raise InvalidInputError(f"image size must be positive, got {self.width}×{self.height}")
        for name, a in (("points", X), ("z_hat_star", zh)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def K_hat(self) -> Intrinsics:
        return self.intrinsics if self.intrinsics_hat is None else self.intrinsics_hat

    @property
    def s_star(self) -> np.ndarray:
        """True desired normalized points s* (n, 2)."""
        return self.points[:, :2] / self.points[:, 2:3]

    @property
    def p_star(self) -> np.ndarray:
        """Desired pixels p* = K s* (n, 2)."""
        return normalized_to_pixels(self.s_star, self.intrinsics.K)

    @property
    def s_hat_star(self) -> np.ndarray:
        """Desired features as the controller sees them, ŝ* = K̂⁻¹ p* (n, 2)."""
        return pixels_to_normalized(self.p_star, self.K_hat.K)

    def law(self, lam: float) -> IBVSLaw:
        """The IBVS law (DESIRED L̂ = L(ẑ*, ŝ*), eq. 6) of this scene."""
        return IBVSLaw(self.s_hat_star, self.z_hat_star, gain=ConstantGain(lam))


def initial_pose(t: np.ndarray, thetau: np.ndarray) -> np.ndarray:
    """T_w_c0 (4×4): camera at translation t (m) and rotation exp([θu]×) (rad) in the desired
    frame."""
    t = np.asarray(t, dtype=float)
    r = np.asarray(thetau, dtype=float)
    if t.shape != (3,) or r.shape != (3,):
        raise ShapeMismatchError(f"t and θu must be 3-vectors, got {t.shape}, {r.shape}")
    T = np.eye(4)
    T[:3, :3] = se3_exp(np.concatenate([np.zeros(3), r]))[:3, :3]
    T[:3, 3] = t
    return T


@dataclass(frozen=True, eq=False)
class FreeCameraRun:
    """The record of one servo, one row per iteration k = 0 … N−1 (state before the move).

    s: (N, n, 2) measured normalized features ŝ_k = K̂⁻¹p_k (with noise); e: (N, 6) task
    function; v: (N, 6) commanded twist (ν, ω); feature_error_px: (N,) exact ‖p_k − p*‖ (px);
    translation: (N, 3) camera position in the desired frame (m); thetau: (N, 3) its rotation
    θu (rad); outcome / outcome_iteration / state: the monitor's verdict.
    """

    s: np.ndarray
    e: np.ndarray
    v: np.ndarray
    feature_error_px: np.ndarray
    translation: np.ndarray
    thetau: np.ndarray
    min_depth: np.ndarray
    state: MonitorState
    config: FreeCameraConfig

    @property
    def outcome(self) -> Outcome | None:
        return self.state.outcome

    @property
    def outcome_iteration(self) -> int | None:
        return self.state.outcome_iteration

    @property
    def iterations(self) -> int:
        return int(self.feature_error_px.shape[0])

    def summary(self) -> dict:
        fe = self.feature_error_px
        k_min = int(np.argmin(fe))
        return {
            "outcome": None if self.outcome is None else self.outcome.value,
            "outcome_iteration": self.outcome_iteration,
            "iterations": self.iterations,
            "feature_error_initial_px": float(fe[0]),
            "feature_error_min_px": float(fe[k_min]),
            "feature_error_min_iteration": k_min,
            "feature_error_final_px": float(fe[-1]),
            "translation_final_mm": float(1e3 * np.linalg.norm(self.translation[-1])),
            "rotation_final_deg": float(np.degrees(np.linalg.norm(self.thetau[-1]))),
            "twist_final": float(np.linalg.norm(self.v[-1])),
            "task_error_final": float(np.linalg.norm(self.e[-1])),
        }


def simulate(scene: FreeCameraScene, T0: np.ndarray, config: FreeCameraConfig) -> FreeCameraRun:
    """Run one free-camera servo from the initial pose T0 = T_w_c0 (4×4) until the monitor
    decides (converged, local minimum, diverged, features lost, iteration cap)."""
    T = np.array(T0, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ShapeMismatchError(f"T0 must be a finite 4×4 pose, got shape {T.shape}")
    crit = config.criteria
    N = crit.max_iterations
    n = scene.points.shape[0]
    law = scene.law(config.lam)
    P = law.L_star_pinv  # 6 × 2n, computed once (DESIRED)
    lam, dt = config.lam, config.dt
    K, Kh = scene.intrinsics, scene.K_hat
    Kt = K.K.T  # p_h = X_c K^T (rows)
    Kh_inv = np.linalg.inv(Kh.K)
    Ah, bh = Kh_inv[:2, :2].T.copy(), Kh_inv[:2, 2].copy()  # ŝ = p Ah + bh
    Xw = scene.points
    p_star = scene.p_star
    s_hat_star = scene.s_hat_star
    lo = np.zeros(2)
    hi = np.array([scene.width - 1.0, scene.height - 1.0])
    noise = (
        np.random.default_rng(config.seed).normal(0.0, config.noise_px, (N, n, 2))
        if config.noise_px > 0
        else None
    )
    S = np.empty((N, n, 2))
    E = np.empty((N, 6))
    V = np.empty((N, 6))
    FE = np.empty(N)
    TR = np.empty((N, 3))
    RR = np.empty((N, 3, 3))
    MD = np.empty(N)
    state = MonitorState()
    k = 0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(N):
            R = T[:3, :3]
            t = T[:3, 3]
            ph = ((Xw - t) @ R) @ Kt
            Z = ph[:, 2]
            p = ph[:, :2] / Z[:, None]
            pm = p if noise is None else p + noise[k]
            sh = pm @ Ah + bh
            e = P @ (sh - s_hat_star).reshape(-1)
            v = -lam * e
            d = (p - p_star).reshape(-1)
            fe = math.sqrt(float(d @ d))
            mind = float(Z.min())
            visible = bool(((p >= lo) & (p <= hi)).all())
            cos = min(1.0, max(-1.0, 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)))
            S[k] = sh
            E[k] = e
            V[k] = v
            FE[k] = fe
            TR[k] = t
            RR[k] = R
            MD[k] = mind
            state = update(
                state,
                MonitorSample(
                    k,
                    fe,
                    math.sqrt(float(t @ t)),
                    math.acos(cos),
                    math.sqrt(float(v @ v)),
                    mind,
                    visible,
                ),
                crit,
            )
            if state.outcome is not None:
                break
            T = T @ se3_exp(dt * v)
    m = k + 1
    return FreeCameraRun(
        s=S[:m],
        e=E[:m],
        v=V[:m],
        feature_error_px=FE[:m],
        translation=TR[:m],
        thetau=so3_log_batch(RR[:m]),
        min_depth=MD[:m],
        state=state,
        config=config,
    )


@dataclass(frozen=True, eq=False)
class BatchResult:
    """B runs of :func:`simulate_batch`: outcomes (list), decision iteration (B,), and the
    per-iteration series (B, N): exact feature error (px), ‖t‖ (m), ‖θu‖ (rad), ‖v‖."""

    outcomes: list
    outcome_iteration: np.ndarray
    feature_error_px: np.ndarray
    translation_norm: np.ndarray
    rotation_norm: np.ndarray
    twist_norm: np.ndarray

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for o in self.outcomes:
            key = "undecided" if o is None else o.value
            out[key] = out.get(key, 0) + 1
        return out


def simulate_batch(
    points: np.ndarray,
    z_hat_star: np.ndarray,
    T0: np.ndarray,
    intrinsics: Intrinsics,
    width: int,
    height: int,
    config: FreeCameraConfig,
    intrinsics_hat: Intrinsics | None = None,
    check_every: int = 50,
) -> BatchResult:
    """B independent servos at once: points (B, n, 3) or (n, 3), ẑ* (B, n) or (n,), T0 (B, 4, 4)
    or (4, 4) (broadcast to the largest B). Same maths as :func:`simulate` (DESIRED L̂⁺ per run,
    batched); noise, if any, is drawn for the whole batch from ``default_rng(seed)`` (so a run's
    noise differs from the single-run stream). Decided runs are frozen; the loop stops once every
    run is decided (checked every ``check_every`` iterations with classify_series)."""
    X = np.asarray(points, dtype=float)
    zh = np.asarray(z_hat_star, dtype=float)
    T = np.asarray(T0, dtype=float)
    X = X[None] if X.ndim == 2 else X
    zh = zh[None] if zh.ndim == 1 else zh
    T = T[None] if T.ndim == 2 else T
    if X.ndim != 3 or X.shape[-1] != 3 or T.shape[-2:] != (4, 4):
        raise ShapeMismatchError(f"points (B, n, 3) and T0 (B, 4, 4), got {X.shape}, {T.shape}")
    n = X.shape[1]
    B = max(X.shape[0], zh.shape[0], T.shape[0])
    X = np.broadcast_to(X, (B, n, 3)).copy()
    zh = np.broadcast_to(as_depths(zh, n, "z_hat_star"), (B, n)).copy()
    T = np.broadcast_to(T, (B, 4, 4)).copy()
    if np.any(X[..., 2] <= 0):
        raise NonPositiveDepthError("every point must be in front of the desired camera")
    crit = config.criteria
    N = crit.max_iterations
    K = intrinsics.K
    Kh = (intrinsics if intrinsics_hat is None else intrinsics_hat).K
    s_star = X[..., :2] / X[..., 2:3]
    p_star = normalized_to_pixels(s_star, K)
    sh_star = pixels_to_normalized(p_star, Kh)
    P = pseudo_inverse(interaction_matrix(sh_star, zh))  # (B, 6, 2n)
    Kinv_h = np.linalg.inv(Kh)
    rng = np.random.default_rng(config.seed) if config.noise_px > 0 else None
    FE = np.full((B, N), np.nan)
    TN = np.full((B, N), np.nan)
    RN = np.full((B, N), np.nan)
    TW = np.full((B, N), np.nan)
    MD = np.full((B, N), np.nan)
    VIS = np.zeros((B, N), dtype=bool)
    active = np.ones(B, dtype=bool)
    last = N
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for k in range(N):
            R = T[:, :3, :3]
            t = T[:, :3, 3]
            Xc = np.einsum("bni,bij->bnj", X - t[:, None, :], R)
            Z = Xc[..., 2]
            m = Xc[..., :2] / Z[..., None]
            p = m @ K[:2, :2].T + K[:2, 2]
            pm = p if rng is None else p + rng.normal(0.0, config.noise_px, p.shape)
            sh = pm @ Kinv_h[:2, :2].T + Kinv_h[:2, 2]
            e = np.einsum("bij,bj->bi", P, (sh - sh_star).reshape(B, -1))
            v = -config.lam * e
            v[~active] = 0.0
            FE[:, k] = np.sqrt(np.sum((p - p_star) ** 2, axis=(1, 2)))
            TN[:, k] = np.linalg.norm(t, axis=1)
            cos = np.clip(0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
            RN[:, k] = np.arccos(cos)
            TW[:, k] = np.linalg.norm(v, axis=1)
            MD[:, k] = Z.min(axis=1)
            VIS[:, k] = np.all(
                (p[..., 0] >= 0)
                & (p[..., 0] <= width - 1)
                & (p[..., 1] >= 0)
                & (p[..., 1] <= height - 1),
                axis=1,
            )
            if (k + 1) % check_every == 0 or k == N - 1:
                res = classify_series(
                    FE[:, : k + 1],
                    TN[:, : k + 1],
                    RN[:, : k + 1],
                    TW[:, : k + 1],
                    MD[:, : k + 1],
                    VIS[:, : k + 1],
                    crit,
                )
                active = res.code < 0
                if not active.any():
                    last = k + 1
                    break
            T = T @ se3_exp_batch(config.dt * v)
    res = classify_series(
        FE[:, :last], TN[:, :last], RN[:, :last], TW[:, :last], MD[:, :last], VIS[:, :last], crit
    )
    return BatchResult(
        outcomes=res.outcomes(),
        outcome_iteration=res.iteration,
        feature_error_px=FE[:, :last],
        translation_norm=TN[:, :last],
        rotation_norm=RN[:, :last],
        twist_norm=TW[:, :last],
    )
