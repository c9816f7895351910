"""Certify-then-servo: explore with a short known translation, estimate ẑ, certify it, servo.

The paper's future work made a scenario (controllers/estimation.py, controllers/margin.py)::

    teach s*           prepare() with the scenario's own guess: s* and its prediction
    explore            a planned translation that keeps the target in view (the rig's
                       plan/advance, the sensor's measurements, the poses from the kinematics)
    certify            every `check_every` views: ẑ*, per-point bounds, the certified margin
                       at ẑ*; stop as soon as every bound is below it
    servo              the certified ẑ through the normal runner pieces (build_rig,
                       build_sensor, prepare, servo), from where the exploration ended
    or NOT_CERTIFIED   when the allowed motion is used up (or the target left the view)

A scenario file asks for it with an ``[estimation]`` section (scenarios/scenario_file.py).

    uv run scenarios/certify.py FILE.toml [FILE.toml ...] [--out DIR] [--steps N] [--seed S]
        [--noise σ] [--ideal-features] [--no-record]

Writes ``<out>/<name>.certify.json`` (and ``<out>/<name>.certify.rrd``: estimated and true
depths with their bounds, the certified margin and the worst bound over the views, the step at
which it turns certified as an event).
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.camera import in_image, pixels_to_normalized
from controllers.depth import DepthInput, DepthState, ExplicitDepth
from controllers.errors import ConfigurationError, IBVSError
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
from controllers.outcome import Outcome
from controllers.servo import ServoResult, ServoSetup, prepare, servo
from controllers.stability import StabilityVerdict
from scenarios.core.jsonio import strict
from scenarios.core.runner import (
    RunOptions,
    _rendered,
    build_rig,
    build_sensor,
    check_options,
    estimated_intrinsics,
    start_pose,
)
from scenarios.core.scenario import Scenario


@dataclass(frozen=True, eq=False)
class Check:
    """One evaluation of the certificate during the exploration: the view index, the baseline
    (m), the estimate's ẑ* (n,) and bounds (n,), the certificate and the estimated noise (px)."""

    view: int
    baseline_m: float
    z_hat: np.ndarray
    bounds: np.ndarray
    certificate: Certificate
    sigma_px: float


@dataclass(frozen=True, eq=False)
class CertifiedRun:
    """How certify-then-servo ended.

    outcome: the servo's outcome, or NOT_CERTIFIED; guess: the prediction of the scenario's own
    ẑ (before any estimation); checks: every certificate evaluation; certified_view: the view
    at which it turned certified (None: never); z_star: the true desired depths (evaluation
    only); result: the servo's result (None when not certified); reason: why it ended.
    """

    scenario: str
    outcome: Outcome
    guess: StabilityVerdict
    checks: tuple[Check, ...]
    certified_view: int | None
    z_star: np.ndarray
    result: ServoResult | None
    reason: str
    poses: np.ndarray = field(default=None)

    @property
    def certified(self) -> bool:
        return self.certified_view is not None

    @property
    def final(self) -> Check | None:
        return self.checks[-1] if self.checks else None

    def summary(self) -> dict:
        final = self.final
        gamma = None if final is None else (final.z_hat / self.z_star).tolist()
        return {
            "scenario": self.scenario,
            "outcome": self.outcome.value,
            "reason": self.reason,
            "guess_prediction": self.guess.to_dict(),
            "certified": self.certified,
            "certified_view": self.certified_view,
            "z_star_true": self.z_star.tolist(),
            "gamma_final": gamma,
            "checks": [
                {
                    "view": c.view,
                    "baseline_m": c.baseline_m,
                    "sigma_px": c.sigma_px,
                    **c.certificate.to_dict(),
                }
                for c in self.checks
            ],
            "servo": None
            if self.result is None
            else {
                "outcome": self.result.outcome.value,
                "iterations": self.result.iterations,
                "reason": self.result.reason,
                "prediction": self.result.prediction.to_dict(),
            },
        }


# --- the exploratory motion ----------------------------------------------------------------
def plan_direction(
    pixels: np.ndarray,
    z_guess: float,
    f: float,
    width: int,
    height: int,
    motion: float,
    margin: float,
) -> tuple[np.ndarray, float]:
    """The camera-frame direction (±x or ±y) whose translation by ``motion`` m keeps the
    points (predicted at the guessed depth: Δp = −f·t/Z) farthest inside the image, and the
    motion allowed along it (shortened so that every point stays ``margin`` px inside)."""
    best = None
    for d in (
        np.array([1.0, 0, 0]),
        np.array([-1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        np.array([0, -1.0, 0]),
    ):
        allowed = motion
        for frac in np.linspace(1.0, 0.05, 20):
            p = pixels - f * frac * motion * d[:2] / z_guess
            if np.all(in_image(p, np.ones(len(p)), width, height, margin)):
                allowed = frac * motion
                break
        else:
            allowed = 0.0
        if best is None or allowed > best[1]:
            best = (d, allowed)
    return best


def known_pose(rig, frame) -> np.ndarray:
    """The camera pose the robot knows: Pinocchio's forward kinematics of the measured joints
    (a calibrated robot); the free camera's own pose when there is no arm."""
    kin = getattr(rig, "kinematics", None)
    if kin is not None and frame.q is not None:
        return kin.camera_pose(frame.q)
    return np.asarray(frame.T_world_cam, dtype=float)


def measured_twist(T_prev: np.ndarray, T: np.ndarray, dt: float) -> np.ndarray:
    """The body twist (ν, ω) that moved the camera from T_prev to T in dt, from the known
    poses: (R_prevᵀ(c − c_prev), θu(R_prevᵀR)) / dt (first order in the step)."""
    R0 = T_prev[:3, :3]
    return np.concatenate([R0.T @ (T[:3, 3] - T_prev[:3, 3]), so3_log(R0.T @ T[:3, :3])]) / dt


def _offline_check(views, setup: ServoSetup, plan: ExplorationPlan) -> tuple[Check, DepthEstimate]:
    T = np.array([v[0] for v in views])
    m = np.array([v[1] for v in views])
    exp = Exploration(T, m, setup.s_hat_star, setup.K_hat.fx)
    try:
        est = estimate_desired_depths(exp, alpha=plan.alpha)
    except IBVSError:  # too little disparity yet: a point behind a camera, a degenerate PnP
        inf = np.full(setup.n_points, math.inf)
        cert = certify(setup.s_hat_star, setup.z_hat_star, inf)
        return Check(len(views) - 1, exp.baseline_m, setup.z_hat_star, inf, cert, math.nan), None
    cert = certify(setup.s_hat_star, est.z_hat, est.bounds)
    return Check(len(views) - 1, exp.baseline_m, est.z_hat, est.bounds, cert, est.sigma_px), est


def explore(
    rig,
    sensor,
    setup: ServoSetup,
    plan: ExplorationPlan,
    z_guess: float,
    rng,
    source: InverseDepthFilter | None = None,
):
    """Move along the planned translation from the start pose, measuring every period; check
    the certificate every ``check_every`` views. Returns (checks, estimate or filter state,
    certified view or None, the last frame, the reason it stopped)."""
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
    steps = math.ceil(allowed / (plan.speed_m_s * rig.control_period))
    twist = np.concatenate([plan.speed_m_s * d, np.zeros(3)])
    previous, views, checks, applied = setup.taught, [], [], np.zeros(6)
    state = None if source is None else source.initial(setup.s_hat_star, setup.z_star)
    est = state
    for k in range(steps + 1):
        meas = sensor.measure(frame, previous, rng)
        if not meas.complete:
            return checks, est, None, frame, f"a point was lost at view {k}"
        previous = meas
        s_hat = pixels_to_normalized(meas.pixels, setup.K_hat.K)
        views.append((known_pose(rig, frame), s_hat))
        if source is not None:
            moved = measured_twist(views[-2][0], views[-1][0], rig.control_period) if k else applied
            inp = DepthInput(s_hat, frame.depths, moved, rig.control_period, frame.time)
            state = source.update(state, inp)
            est = state
        due = k + 1 >= plan.min_views and (k % plan.check_every == 0 or k == steps)
        if due:
            if source is None:
                check, est = _offline_check(views, setup, plan)
            else:
                cert = state.memo.certificate
                if cert is not None:
                    c = views[0][0][:3, 3] - views[-1][0][:3, 3]
                    check = Check(
                        k, float(np.linalg.norm(c)), state.z_hat, cert.bounds, cert, math.nan
                    )
                else:
                    check = None
            if check is not None:
                checks.append(check)
                if check.certificate.holds:
                    frame = _go_back(rig, sensor, frame, -twist, k)
                    return checks, est, k, frame, f"certified at view {k}"
        if k == steps:
            break
        cmd = rig.plan(frame, twist)
        frame = rig.advance(cmd, image=sensor.needs_image)
        applied = cmd.achieved
    return (
        checks,
        est,
        None,
        frame,
        (
            f"not certified within the allowed motion ({allowed * 1e3:.0f} mm): worst bound "
            f"{checks[-1].certificate.worst_bound:.4f} ≥ margin {checks[-1].certificate.margin:.4f}"
            if checks
            else "no certificate could be evaluated"
        ),
    )


def _go_back(rig, sensor, frame, twist: np.ndarray, steps: int):
    """Undo the exploratory translation (the same planned motion reversed), so the servo starts
    where the scenario starts; returns the last frame."""
    for _ in range(steps):
        frame = rig.advance(rig.plan(frame, twist), image=sensor.needs_image)
    return frame


class _Continued:
    """A depth source that starts from a given state (the on-line filter after exploring)."""

    def __init__(self, source, state: DepthState) -> None:
        self.source, self.state = source, state

    def initial(self, s_hat_star, z_star) -> DepthState:
        return self.state

    def update(self, state, inp):
        return self.source.update(state, inp)

    def describe(self) -> str:
        return self.source.describe() + " (continued from the exploration)"


def _servo_source(scn: Scenario, source, est, T_end_known: np.ndarray):
    """The depth source the certified servo uses: the on-line filter continued, ẑ* for
    DESIRED, the triangulated points carried by the motion for CURRENT/MEAN."""
    if source is not None:
        return _Continued(source, est)
    if scn.choice is InteractionChoice.DESIRED:
        return ExplicitDepth(tuple(float(z) for z in est.z_hat))
    carried = CarriedDepths.from_estimate(est)
    T_start = invert(est.T_world_cam_star) @ T_end_known
    return _CarriedStart(carried, T_start)


@dataclass(frozen=True)
class _CarriedStart:
    """CarriedDepths whose pose starts at T_star_start (the servo's start) after s*."""

    carried: CarriedDepths
    T_star_start: np.ndarray

    def initial(self, s_hat_star, z_star) -> DepthState:
        st = self.carried.initial(s_hat_star, z_star)
        return DepthState(st.z_hat, None)

    def update(self, state, inp):
        T = self.T_star_start if state.memo is None else state.memo
        return self.carried.update(DepthState(state.z_hat, T), inp)

    def describe(self) -> str:
        return self.carried.describe()


# --- one run -------------------------------------------------------------------------------
def run_certified(scn: Scenario, opts: RunOptions | None = None, servo_depth=None) -> CertifiedRun:
    """Certify-then-servo of one scenario (module docstring); writes its JSON when ``opts.out``.

    ``servo_depth``: servo with this depth model instead of the certified estimate (e.g. the
    exact depths: the reference that measures the rendered-detection floor from the same
    start); the exploration and the certificate are unchanged."""
    opts = RunOptions() if opts is None else opts
    plan = scn.estimation
    if not isinstance(plan, ExplorationPlan):
        raise ConfigurationError(f"{scn.name}: no [estimation] section: nothing to certify")
    steps = check_options(opts) or scn.steps
    sensor = build_sensor(scn, opts)
    rig = build_rig(scn, opts.seed)
    rng = np.random.default_rng(opts.seed)
    rule = scn.rule(steps, _rendered(scn, opts))
    K_hat = estimated_intrinsics(scn)
    try:
        setup = prepare(
            rig, sensor, scn.depth, scn.law, rule, scn.T_world_cam_star, start_pose(scn), K_hat
        )
        guess = setup.prediction
        z_guess = float(np.median(setup.z_hat_star))
        source = None
        if plan.method == "online":
            source = InverseDepthFilter(z_guess, alpha=plan.alpha)
        checks, est, view, frame, reason = explore(rig, sensor, setup, plan, z_guess, rng, source)
        result = None
        if view is None:
            outcome = Outcome.NOT_CERTIFIED
        else:
            T_end = known_pose(rig, frame)
            depth = _servo_source(scn, source, est, T_end) if servo_depth is None else servo_depth
            setup2 = prepare(
                rig, sensor, depth, scn.law, rule, scn.T_world_cam_star, frame.T_world_cam, K_hat
            )
            result = servo(rig, sensor, depth, setup2, (), seed=opts.seed)
            outcome = result.outcome
            reason = f"{reason}; servo: {result.reason}"
    except IBVSError as exc:
        raise ConfigurationError(f"{scn.name}: {exc}") from exc
    finally:
        rig.close()
    run = CertifiedRun(
        scn.name, outcome, guess, tuple(checks), view, np.array(setup.z_star), result, reason
    )
    if opts.out is not None:
        out = Path(opts.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / f"{scn.name}.certify.json").write_text(
            json.dumps(strict(run.summary()), indent=1, allow_nan=False)
        )
        if opts.record:
            write_recording(run, out / f"{scn.name}.certify.rrd")
    return run


def write_recording(run: CertifiedRun, path: Path) -> Path:
    """A small Rerun recording of the certification (its own file beside the servo's): per
    check, the estimated and true depths with their bounds, the certified margin and the worst
    bound, a "certified" event; then the servo's ‖p − p*‖. Timeline "view" (exploration) and
    "step" (servo)."""
    import rerun as rr

    rec = rr.RecordingStream(f"certify_{run.scenario}")
    rec.save(str(path))
    for c in run.checks:
        rec.set_time("view", sequence=c.view)
        for i, (zh, b, zt) in enumerate(zip(c.z_hat, c.bounds, run.z_star)):
            b = min(float(b), 1.0)
            rec.log(f"estimation/depth/{i}/estimate", rr.Scalars(float(zh)))
            rec.log(f"estimation/depth/{i}/true", rr.Scalars(float(zt)))
            # |ẑ/z − 1| ≤ b  ⇔  z ∈ [ẑ/(1 + b), ẑ/(1 − b)]
            rec.log(f"estimation/depth/{i}/bound_low", rr.Scalars(float(zh) / (1 + b)))
            rec.log(f"estimation/depth/{i}/bound_high", rr.Scalars(float(zh) / max(1 - b, 1e-3)))
        rec.log("estimation/certificate/margin", rr.Scalars(c.certificate.margin))
        rec.log("estimation/certificate/paper_margin", rr.Scalars(c.certificate.paper_margin))
        rec.log("estimation/certificate/worst_bound", rr.Scalars(min(c.certificate.worst_bound, 1)))
        if c.view == run.certified_view:
            rec.log("estimation/events", rr.TextLog(f"certified at view {c.view}", level="INFO"))
    if run.certified_view is None:
        rec.log("estimation/events", rr.TextLog(run.reason, level="WARN"))
    if run.result is not None:
        for k, fe in enumerate(run.result.trace.feature_error_px):
            rec.set_time("step", sequence=k)
            rec.log("servo/feature_error_px", rr.Scalars(float(fe)))
    rec.flush()
    return path


def main(argv=None) -> int:
    from scenarios.core.cli import check_out_dir, handle_termination
    from scenarios.core.run_files import load_all, parser

    p = parser(__doc__.split("\n\n")[0])
    args = p.parse_intermixed_args(argv)
    try:
        scenarios = load_all(args.files, args.only)
        for s in scenarios:
            if s.estimation is None:
                raise ConfigurationError(f"{s.name}: the file has no [estimation] section")
        out = check_out_dir(args.out)
    except ConfigurationError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    handle_termination()
    opts = RunOptions(
        out=out,
        steps=args.steps,
        seed=args.seed,
        ideal_features=args.ideal_features,
        record=not args.no_record,
        noise_px=args.noise,
    )
    for scn in scenarios:
        run = run_certified(scn, opts)
        print(
            f"== {scn.name}: guess predicted {'stable' if run.guess.stable else 'UNSTABLE'}; "
            f"{run.outcome.value}: {run.reason}"
        )
    return 0
