"""The paper's free-flying camera (section IV-C) as scenarios: the one servo loop driving the
:class:`sim.free_camera.FreeCamera` rig with the ideal sensor.

World frame = the desired camera frame (optical: x right, y down, z forward). The target is a
set of n 3-D points X_i (n, 3) in that frame; at the desired pose they project to s*. Per
iteration (period Δt) the loop of :mod:`controllers.servo` measures p_k (+ optional N(0, σ²)
pixel noise), ŝ_k = K̂⁻¹p_k, e_k = L̂⁺(ŝ_k − ŝ*), v_k = −λe_k (eq. 6) and the camera moves by
T_{k+1} = T_k·exp(Δt v_k^). L̂ is DESIRED (the paper's analysis point), CURRENT or MEAN.

:func:`simulate` runs one servo and returns every iteration (:class:`FreeCameraRun`);
:func:`simulate_batch` runs B independent servos at once (:func:`controllers.batch.servo_batch`,
the same maths vectorized over the batch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.batch import BatchResult, servo_batch
from controllers.camera import Intrinsics, normalized_to_pixels, pixels_to_normalized
from controllers.depth import ExplicitDepth
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.ibvs import ConstantGain, IBVSLaw, InteractionChoice, LawConfig
from controllers.interaction import as_depths
from controllers.lie import as_transform, offset_pose
from controllers.outcome import MonitorState, Outcome, OutcomeCriteria, OutcomeRule
from controllers.sensors import IdealSensor, with_noise
from controllers.servo import ServoResult, run_servo
from sim.free_camera import FreeCamera

__all__ = [
    "BatchResult",
    "FreeCameraConfig",
    "FreeCameraRun",
    "FreeCameraScene",
    "initial_pose",
    "simulate",
    "simulate_batch",
]


@dataclass(frozen=True)
class FreeCameraConfig:
    """Loop parameters: gain λ (1/s, eq. 6), iteration period Δt (s), pixel noise σ (px) and
    its seed, the outcome criteria (which hold the iteration budget), the choice of L̂ and the
    integrator of the camera pose ("exp" or Corke's "first_order")."""

    lam: float = 1.0
    dt: float = 0.1
    noise_px: float = 0.0
    seed: int = 0
    criteria: OutcomeCriteria = field(default_factory=OutcomeCriteria)
    choice: InteractionChoice = InteractionChoice.DESIRED
    integrator: str = "exp"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lam) and self.lam > 0):
            raise InvalidInputError(f"gain λ must be finite and > 0, got {self.lam}")
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InvalidInputError(f"iteration period Δt must be finite and > 0, got {self.dt}")
        if not (math.isfinite(self.noise_px) and self.noise_px >= 0):
            raise InvalidInputError(f"pixel noise σ must be finite and ≥ 0, got {self.noise_px}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise InvalidInputError(f"seed must be an integer ≥ 0, got {self.seed!r}")
        object.__setattr__(self, "choice", InteractionChoice.parse(self.choice))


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

    def law(self, lam: float, choice=InteractionChoice.DESIRED) -> IBVSLaw:
        """The IBVS law (L̂ of ``choice`` at (ŝ*, ẑ*), eq. 6) of this scene."""
        return IBVSLaw(self.s_hat_star, self.z_hat_star, choice, ConstantGain(lam))


def initial_pose(t: np.ndarray, thetau: np.ndarray) -> np.ndarray:
    """T_w_c0 (4×4): camera at translation t (m) and rotation exp([θu]×) (rad) in the desired
    frame."""
    return offset_pose(np.eye(4), t, thetau)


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
    result: ServoResult | None = None

    @classmethod
    def from_result(cls, res: ServoResult, config: FreeCameraConfig) -> FreeCameraRun:
        tr = res.trace
        s = pixels_to_normalized(np.nan_to_num(tr.pixels), res.setup.K_hat.K)
        return cls(
            s=s,
            e=tr.task_error,
            v=tr.twist,
            feature_error_px=tr.feature_error_px,
            translation=tr.translation_error,
            thetau=tr.rotation_error,
            min_depth=tr.min_depth,
            state=res.state,
            config=config,
            result=res,
        )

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


def simulate(
    scene: FreeCameraScene, T0: np.ndarray, config: FreeCameraConfig, depth=None
) -> FreeCameraRun:
    """Run one free-camera servo from the initial pose T0 = T_w_c0 (4×4) until the monitor
    decides. ``depth``: the depth model of CURRENT / MEAN L̂ (default: ẑ* per point, fixed)."""
    T0 = as_transform(T0, "T0")
    rig = FreeCamera(
        scene.points, scene.intrinsics, scene.width, scene.height, config.dt, config.integrator
    )
    res = run_servo(
        rig,
        with_noise(IdealSensor(), config.noise_px),
        ExplicitDepth(tuple(scene.z_hat_star)) if depth is None else depth,
        LawConfig(config.choice, ConstantGain(config.lam)),
        OutcomeRule(config.criteria),
        np.eye(4),
        T0,
        K_hat=scene.K_hat,
        seed=config.seed,
    )
    return FreeCameraRun.from_result(res, config)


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
    depth_ratio: np.ndarray | None = None,
    keep_series: bool = False,
) -> BatchResult:
    """B independent servos at once (:func:`controllers.batch.servo_batch`): points (B, n, 3)
    or (n, 3), ẑ* (B, n) or (n,), T0 (B, 4, 4) or (4, 4). Run b draws its pixel noise from
    ``default_rng(config.seed + b)``: it equals ``simulate`` with that seed."""
    B = max(
        len(points) if np.ndim(points) == 3 else 1,
        len(z_hat_star) if np.ndim(z_hat_star) == 2 else 1,
        len(T0) if np.ndim(T0) == 3 else 1,
    )
    return servo_batch(
        points,
        z_hat_star,
        T0,
        intrinsics,
        width,
        height,
        lam=config.lam,
        dt=config.dt,
        criteria=config.criteria,
        choice=config.choice,
        intrinsics_hat=intrinsics_hat,
        depth_ratio=depth_ratio,
        noise_px=config.noise_px,
        seeds=config.seed + np.arange(B),
        check_every=check_every,
        keep_series=keep_series,
    )
