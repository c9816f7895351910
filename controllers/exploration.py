"""The exploration phase of certify-then-servo: a short known translation that keeps the target
in view, the depth estimate from it and its certificate (the paper's future work, §V).

Written against the same seams as the servo loop (:mod:`controllers.servo`): a camera rig, a
feature sensor and a :class:`controllers.servo.ServoSetup` (s* taught at the desired pose, K̂,
the scenario's guess ẑ*). :func:`explore` moves the camera along the planned direction from the
start pose, measures every period and evaluates the certificate every ``check_every`` views
(:func:`controllers.estimation.certify`: every relative bound below the certified margin). As
soon as it holds the camera goes back along the same planned motion and the servo starts where
the scenario starts; when the allowed motion is used up (or a point is lost) it is refused.

The certified servo's depth source (:func:`certified_source`) is the certified estimate itself,
carried by the known motion — never an estimate updated after the certificate: the on-line
filter fed the servo's own image motion is biased (near the goal the motion is caused by the
detection noise it is regressed on) and drifts out of its certified bound (measured on the
rendered Panda: +4 % after 60 servo periods, +10 % after 600).

``observe(step)`` (optional) sees every exploration step (:class:`ExplorationStep`): the
recorder draws the robot, the image, the path and the estimates with their bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.camera import in_image, pixels_to_normalized
from controllers.depth import DepthInput, DepthState, ExplicitDepth
from controllers.errors import IBVSError
from controllers.estimation import (
    CarriedDepths,
    Certificate,
    DepthEstimate,
    Exploration,
    ExplorationPlan,
    InverseDepthFilter,
    certify,
    estimate_desired_depths,
)
from controllers.ibvs import InteractionChoice
from controllers.lie import invert, so3_log
from controllers.rig import Frame
from controllers.sensors import Measurement


@dataclass(frozen=True, eq=False)
class Check:
    """One evaluation of the certificate: the step and view index, the baseline (m), the
    estimate's ẑ* (n,) (m) and relative bounds b (n,) (|ẑ/z − 1| ≤ b), the certificate and the
    estimated detection noise σ̂ (px; NaN for the on-line filter)."""

    step: int
    view: int
    baseline_m: float
    z_hat: np.ndarray
    bounds: np.ndarray
    certificate: Certificate
    sigma_px: float

    def to_dict(self) -> dict:
        return {
            "step": self.step,
            "view": self.view,
            "baseline_m": self.baseline_m,
            "sigma_px": self.sigma_px,
            **self.certificate.to_dict(),
        }


@dataclass(frozen=True, eq=False)
class ExplorationStep:
    """What one exploration period hands to ``observe``: the step index (0 = the start pose),
    the frame, the measurement, the commanded twist (6,) (ν m/s, ω rad/s, optical frame), the
    phase ("explore" or "return") and the certificate check made at this step (None: none)."""

    step: int
    frame: Frame
    measurement: Measurement
    twist: np.ndarray
    phase: str
    check: Check | None = None


@dataclass(frozen=True, eq=False)
class ExplorationResult:
    """How the exploration ended: every check, the view at which the certificate held (None:
    refused), the estimate (offline: a DepthEstimate; online: the filter's DepthState), the
    last frame, the number of periods observed (there and back), why it stopped, the
    on-line filter that made the estimate (None: offline) and, for it, the certified view's
    known pose T_world_cam (4×4) and its points ŝ (n, 2) (None: offline or not certified)."""

    checks: tuple[Check, ...]
    certified_view: int | None
    estimate: object
    frame: Frame
    steps: int
    reason: str
    source: InverseDepthFilter | None = None
    certified_pose: np.ndarray | None = None
    certified_points: np.ndarray | None = None

    @property
    def certified(self) -> bool:
        return self.certified_view is not None

    @property
    def final(self) -> Check | None:
        return self.checks[-1] if self.checks else None


# --- the planned motion --------------------------------------------------------------------------
def plan_direction(
    pixels: np.ndarray,
    z_guess: float,
    f: float,
    width: int,
    height: int,
    motion: float,
    margin: float,
) -> tuple[np.ndarray, float]:
    """The camera-frame direction (±x or ±y) whose translation by ``motion`` (m) keeps the
    points (predicted at the guessed depth ``z_guess`` (m): Δp = −f·t/Z, f in px) farthest
    inside the W×H image, and the motion allowed along it (m; shortened so that every point
    stays ``margin`` px inside)."""
    best = None
    for d in (
        np.array([1.0, 0, 0]),
        np.array([-1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        np.array([0, -1.0, 0]),
    ):
        allowed = 0.0
        for frac in np.linspace(1.0, 0.05, 20):
            p = pixels - f * frac * motion * d[:2] / z_guess
            if np.all(in_image(p, np.ones(len(p)), width, height, margin)):
                allowed = frac * motion
                break
        if best is None or allowed > best[1]:
            best = (d, allowed)
    return best


def known_pose(rig, frame: Frame) -> np.ndarray:
    """The camera pose T_world_cam (4×4) the robot knows: the forward kinematics of the
    measured joints (a calibrated arm), the frame's own pose when the rig has no arm."""
    kin = getattr(rig, "kinematics", None)
    if kin is not None and frame.q is not None:
        return kin.camera_pose(frame.q)
    return np.asarray(frame.T_world_cam, dtype=float)


def measured_twist(T_prev: np.ndarray, T: np.ndarray, dt: float) -> np.ndarray:
    """The body twist (ν m/s, ω rad/s) that moved the camera from T_prev to T in dt (s), from
    the known poses: (R_prevᵀ(c − c_prev), θu(R_prevᵀR)) / dt (first order in the step)."""
    R0 = T_prev[:3, :3]
    return np.concatenate([R0.T @ (T[:3, 3] - T_prev[:3, 3]), so3_log(R0.T @ T[:3, :3])]) / dt


def offline_check(views, setup, plan: ExplorationPlan, step: int) -> tuple[Check, object]:
    """Triangulation + PnP of s* from the views so far (known poses, ŝ), then the certificate;
    too little disparity (a point behind a camera, a degenerate PnP) gives infinite bounds."""
    T = np.array([v[0] for v in views])
    m = np.array([v[1] for v in views])
    exp = Exploration(T, m, setup.s_hat_star, setup.K_hat.fx)
    view = len(views) - 1
    try:
        est: DepthEstimate = estimate_desired_depths(exp, alpha=plan.alpha)
    except IBVSError:
        inf = np.full(setup.n_points, math.inf)
        cert = certify(setup.s_hat_star, setup.z_hat_star, inf)
        return Check(step, view, exp.baseline_m, setup.z_hat_star, inf, cert, math.nan), None
    cert = certify(setup.s_hat_star, est.z_hat, est.bounds)
    return Check(step, view, exp.baseline_m, est.z_hat, est.bounds, cert, est.sigma_px), est


def online_check(state: DepthState, views, step: int) -> Check | None:
    """The on-line filter's own certificate at this view (None before any motion)."""
    cert = state.memo.certificate
    if cert is None:
        return None
    baseline = float(np.linalg.norm(views[0][0][:3, 3] - views[-1][0][:3, 3]))
    return Check(step, len(views) - 1, baseline, state.z_hat, cert.bounds, cert, math.nan)


# --- the exploration ----------------------------------------------------------------------------
def explore(
    rig,
    sensor,
    setup,
    plan: ExplorationPlan,
    rng: np.random.Generator,
    observe: Callable[[ExplorationStep], None] | None = None,
) -> ExplorationResult:
    """Move along the planned translation from the start pose, measuring every period, and
    check the certificate every ``check_every`` views from ``min_views`` on; certified: go back
    to the start along the same motion (module docstring)."""
    observe = observe or (lambda step: None)
    z_guess = float(np.median(setup.z_hat_star))
    source = InverseDepthFilter(z_guess, alpha=plan.alpha) if plan.method == "online" else None
    frame = rig.reset(setup.T_world_cam_start, image=sensor.needs_image)
    d, allowed = plan_direction(
        frame.pixels,
        z_guess,
        setup.K.fx,
        rig.width,
        rig.height,
        plan.max_motion_m,
        plan.image_margin_px,
    )
    n = math.ceil(allowed / (plan.speed_m_s * rig.control_period))
    twist = np.concatenate([plan.speed_m_s * d, np.zeros(3)])
    previous, views, checks, applied = setup.taught, [], [], np.zeros(6)
    est = None if source is None else source.initial(setup.s_hat_star, setup.z_star)
    for k in range(n + 1):
        meas = sensor.measure(frame, previous, rng)
        if not meas.complete:
            observe(ExplorationStep(k, frame, meas, np.zeros(6), "explore"))
            reason = f"a point was lost at view {k} of the exploration"
            return ExplorationResult(tuple(checks), None, est, frame, k + 1, reason, source)
        previous = meas
        views.append((known_pose(rig, frame), pixels_to_normalized(meas.pixels, setup.K_hat.K)))
        if source is not None:
            moved = measured_twist(views[-2][0], views[-1][0], rig.control_period) if k else applied
            inp = DepthInput(views[-1][1], frame.depths, moved, rig.control_period, frame.time)
            est = source.update(est, inp)
        check = None
        if k + 1 >= plan.min_views and (k % plan.check_every == 0 or k == n):
            if source is None:
                check, est = offline_check(views, setup, plan, k)
            else:
                check = online_check(est, views, k)
            if check is not None:
                checks.append(check)
        moving = k < n and not (check is not None and check.certificate.holds)
        observe(ExplorationStep(k, frame, meas, twist if moving else np.zeros(6), "explore", check))
        if check is not None and check.certificate.holds:
            frame = go_back(rig, sensor, frame, meas, -twist, k, observe)
            reason = f"certified at view {k}"
            pose, points = (None, None) if source is None else views[-1]
            return ExplorationResult(
                tuple(checks), k, est, frame, 2 * k + 1, reason, source, pose, points
            )
        if k == n:
            break
        cmd = rig.plan(frame, twist)
        frame = rig.advance(cmd, image=sensor.needs_image)
        applied = cmd.achieved
    reason = (
        f"not certified within the allowed motion ({allowed * 1e3:.0f} mm): worst bound "
        f"{checks[-1].certificate.worst_bound:.4f} ≥ margin {checks[-1].certificate.margin:.4f}"
        if checks
        else "no certificate could be evaluated"
    )
    return ExplorationResult(tuple(checks), None, est, frame, n + 1, reason, source)


def go_back(rig, sensor, frame: Frame, previous, twist: np.ndarray, steps: int, observe) -> Frame:
    """Undo the exploratory translation (the same planned motion reversed, ``steps`` periods),
    so the servo starts where the scenario starts; each period is observed as "return" (its
    measurement, tracked from ``previous``, is for the observers: the estimate is made)."""
    for j in range(steps):
        frame = rig.advance(rig.plan(frame, twist), image=sensor.needs_image)
        previous = sensor.measure(frame, previous, np.random.default_rng(0))
        moving = twist if j < steps - 1 else np.zeros(6)
        observe(ExplorationStep(steps + 1 + j, frame, previous, moving, "return"))
    return frame


# --- the certified servo's depth source ---------------------------------------------------------
@dataclass(frozen=True, eq=False)
class CarriedCertified:
    """The on-line filter's certified estimate, frozen when the certificate held and carried by
    the known motion: the points X_i = ẑ_i (ŝ_i, 1) of the certified view, put in the world by
    that view's known pose; ẑ(t)_i is the depth of X_i in the camera at the pose carried from
    the servo's start T_world_cam_start by the measured motion (``DepthInput.motion``, the
    rig's calibrated poses). ẑ* at s* is the certified ẑ itself (the exploration translates in
    the image plane, which leaves the depths unchanged). The memo is the pose T_world_cam(t)."""

    z_certified: np.ndarray
    X_world: np.ndarray
    T_world_cam_start: np.ndarray
    description: str = "on-line filter, certified estimate carried by the known motion"

    @classmethod
    def from_exploration(cls, ex: ExplorationResult, T_world_cam_start: np.ndarray):
        z = np.asarray(ex.estimate.z_hat, dtype=float)
        s = np.asarray(ex.certified_points, dtype=float)
        X_cam = z[:, None] * np.column_stack([s, np.ones(len(s))])
        T = np.asarray(ex.certified_pose, dtype=float)
        X_world = X_cam @ T[:3, :3].T + T[:3, 3]
        return cls(z.copy(), X_world, np.asarray(T_world_cam_start, dtype=float).copy())

    def initial(self, s_hat_star, z_star) -> DepthState:
        return DepthState(self.z_certified.copy(), self.T_world_cam_start)

    def update(self, state: DepthState, inp: DepthInput) -> DepthState:
        T = state.memo if inp.motion is None else state.memo @ np.asarray(inp.motion, float)
        Ti = invert(T)
        Z = self.X_world @ Ti[2, :3] + Ti[2, 3]
        return DepthState(np.maximum(Z, 1e-6), T)

    def describe(self) -> str:
        return self.description


@dataclass(frozen=True)
class CarriedFromStart:
    """CarriedDepths whose pose starts at T_star_start (4×4: the servo's start in the desired
    frame), not at s*."""

    carried: CarriedDepths
    T_star_start: np.ndarray

    def initial(self, s_hat_star, z_star) -> DepthState:
        return DepthState(self.carried.initial(s_hat_star, z_star).z_hat, None)

    def update(self, state, inp):
        T = self.T_star_start if state.memo is None else state.memo
        return self.carried.update(DepthState(state.z_hat, T), inp)

    def describe(self) -> str:
        return self.carried.describe()


def certified_source(choice: InteractionChoice, ex: ExplorationResult, T_end: np.ndarray):
    """The depth source of the certified servo, from the certified estimate only (module
    docstring): the on-line filter's estimate carried by the known motion from the servo's
    start ``T_end`` (T_world_cam, 4×4: where the exploration ended); for the offline estimate,
    ẑ* for DESIRED and the triangulated points carried by the motion from ``T_end`` for
    CURRENT / MEAN."""
    if ex.source is not None:
        return CarriedCertified.from_exploration(ex, T_end)
    if choice is InteractionChoice.DESIRED:
        return ExplicitDepth(tuple(float(z) for z in ex.estimate.z_hat))
    T_start = invert(ex.estimate.T_world_cam_star) @ T_end
    return CarriedFromStart(CarriedDepths.from_estimate(ex.estimate), T_start)
