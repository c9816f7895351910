"""The one servo loop: a camera rig, a feature sensor, a law, a depth source and observers.

Written once for every world (the free-flying camera and the MuJoCo Panda are two rigs behind
:class:`controllers.rig.CameraRig`)::

    setup = prepare(rig, sensor, depth, law, rule, T_world_cam_star, T_world_cam_start)
    result = servo(rig, sensor, setup, observers, seed=seed)
    # or both at once: run_servo(...)

:func:`prepare` fixes what the run knows before moving: the camera is put at the desired pose
and the sensor teaches s* there (noise-free); ẑ* comes from the depth source at s*, and the
analysis predicts the outcome at s = s* (eig Q = −L̂⁺L, Routh–Hurwitz, Σμ|δ|; K̂ may differ
from K); the law (:class:`controllers.ibvs.IBVSLaw`) is built at (ŝ*, ẑ*).

:func:`servo` then runs, per control period k::

    s_k     the sensor's measurement of the frame (pixels, then ŝ = K̂⁻¹p)
    ẑ(t)    the depth source's update (CURRENT / MEAN only; DESIRED uses ẑ*)
    v_k     the law v = −λ L̂⁺(ŝ − ŝ*) (eq. 6)
    plan    what the rig will do with v_k (joint limit, singular, saturated)
    judge   the outcome rule on the *true* state: ‖p − p*‖ of the exact projections (px),
            the camera pose error, ‖v‖, visibility (controllers.outcome)
    observe every observer sees the step; then the rig advances one period

The loop returns a :class:`ServoResult`; it writes no file and prints nothing. Ctrl-C (and the
signals a caller maps to KeyboardInterrupt) ends the run as ``interrupted``; a project error
raised by the rig or the sensor ends it as ``error``; a law that cannot be evaluated ends it
as ``law_undefined``. In every case each observer's ``end`` is called with the result, so
every observer is always closed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from controllers.arrays import readonly, vector_norm
from controllers.camera import (
    Intrinsics,
    apply_normalizing_map,
    normalizing_map,
    pixels_to_normalized,
)
from controllers.depth import DepthInput, DepthSource, DepthState, as_depth_source
from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import IBVSCommand, IBVSLaw, InteractionChoice, LawConfig
from controllers.interaction import as_depths
from controllers.lie import as_transform, invert, rotation_angle, so3_log_batch
from controllers.outcome import (
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeRule,
    explain,
    finish,
    observed_stable,
)
from controllers.rig import CameraRig, Frame, RigCommand
from controllers.sensors import FeatureSensor, Measurement
from controllers.stability import StabilityVerdict, equilibrium_from_pixels, predict_at

_NAN6 = readonly(np.full(6, np.nan))
_ZERO6 = readonly(np.zeros(6))
_EYE4 = readonly(np.eye(4))
STAGES = ("measure", "control", "plan", "judge", "observe", "advance")


@dataclass(frozen=True, eq=False)
class ServoSetup:
    """What a run fixes before moving (arrays read-only).

    K / K_hat: true and estimated intrinsics; T_world_cam_star / T_world_cam_start: desired
    and start poses of the optical frame; p_star: the taught desired points (pixels);
    p_star_exact: the exact projection at the desired pose (the reference of the true feature
    error); z_star: true desired depths; s_hat_star = K̂⁻¹p*; z_hat_star: the assumed ẑ*;
    prediction: the analysis at s = s*; law: the IBVS law; rule: how the run is judged;
    depth: the depth source (the one the loop updates); depth_state: its state at s*; taught:
    the sensor's desired measurement.
    """

    K: Intrinsics
    K_hat: Intrinsics
    T_world_cam_star: np.ndarray
    T_world_cam_start: np.ndarray
    p_star: np.ndarray
    p_star_exact: np.ndarray
    z_star: np.ndarray
    s_hat_star: np.ndarray
    z_hat_star: np.ndarray
    prediction: StabilityVerdict
    law: IBVSLaw
    rule: OutcomeRule
    depth: DepthSource
    depth_state: DepthState
    taught: Measurement
    depth_description: str = ""

    @property
    def steps(self) -> int:
        return self.rule.criteria.max_iterations

    @property
    def n_points(self) -> int:
        return self.p_star.shape[0]


@dataclass(frozen=True, eq=False)
class StepRecord:
    """One control period as the observers see it.

    frame: what the rig observed; measurement: the sensor's points; s_hat (n, 2) or None
    (incomplete measurement); z_hat: the assumed depths the law used (ẑ* for DESIRED);
    command: the law's output (None when not evaluated); rig: what the rig will do (None when
    not planned); feature_error_px (n,): per-point ‖p_i − p_i*‖ of the exact projections;
    translation_error (3,) / R_error (3×3): the camera pose in the desired camera frame;
    sample / state: the monitor's view and verdict after this step; law_error: why the law
    could not be evaluated, if so; depth: the depth source's state after this step (an
    estimator's memo: estimates, bounds, certificates). A record holds its frame, hence a
    rendered frame's image (0.9 MB): an observer keeps what it needs of it, not the record.
    """

    iteration: int
    frame: Frame
    measurement: Measurement
    s_hat: np.ndarray | None
    z_hat: np.ndarray
    command: IBVSCommand | None
    rig: RigCommand | None
    feature_error_px: np.ndarray
    translation_error: np.ndarray
    R_error: np.ndarray
    sample: MonitorSample
    state: MonitorState
    law_error: str | None = None
    depth: DepthState | None = None

    @property
    def twist(self) -> np.ndarray:
        return np.zeros(6) if self.command is None else self.command.v


@dataclass(frozen=True, eq=False)
class Trace:
    """Per-iteration series of a run (arrays over the k iterations run).

    time (s); feature_error_px: ‖p − p*‖ of the exact projections; measured_error_px: ‖s − s*‖
    of the measured points (NaN when incomplete); translation_error (k, 3) m and
    rotation_error (k, 3) θu rad: the camera pose in the desired camera frame; twist (k, 6):
    the commanded (ν, ω); achieved_twist (k, 6): what the rig did; actuation (k, m): q̇ of an
    arm (m = 0 for the free camera); q (k, m): joint positions; task_error (k, 6): e = L̂⁺(s − s*)
    (NaN rows where the law was not evaluated);
    z_hat (k, n): the depths the law used; depths (k, n): the true depths; pixels (k, n, 2):
    the measured points; min_depth (k,).
    """

    time: np.ndarray
    feature_error_px: np.ndarray
    measured_error_px: np.ndarray
    translation_error: np.ndarray
    rotation_error: np.ndarray
    twist: np.ndarray
    achieved_twist: np.ndarray
    actuation: np.ndarray
    q: np.ndarray
    task_error: np.ndarray
    z_hat: np.ndarray
    depths: np.ndarray
    pixels: np.ndarray

    @property
    def iterations(self) -> int:
        return int(self.feature_error_px.shape[0])

    @property
    def task_error_norm(self) -> np.ndarray:
        return np.linalg.norm(self.task_error, axis=1)

    @property
    def min_depth(self) -> np.ndarray:
        return self.depths.min(axis=1) if self.depths.size else np.zeros(0)


@dataclass(frozen=True, eq=False)
class ServoResult:
    """How a run ended: the outcome and its iteration, the monitor's final state, the setup
    (with the prediction), the trace, the per-stage timings (ms per step) and the message of a
    run that ended on an error, an interruption or a law that could not be evaluated."""

    outcome: Outcome
    outcome_iteration: int | None
    state: MonitorState
    setup: ServoSetup
    trace: Trace
    timings: dict
    error: str | None = None

    @property
    def iterations(self) -> int:
        return self.trace.iterations

    @property
    def prediction(self) -> StabilityVerdict:
        return self.setup.prediction

    @property
    def observed_stable(self) -> bool | None:
        return observed_stable(self.outcome)

    @property
    def reason(self) -> str:
        """Why the run ended as it did, with the numbers that decided it."""
        return explain(self.state, self.setup.rule.criteria, self.error)

    @property
    def prediction_agrees(self) -> bool | None:
        obs = self.observed_stable
        return None if obs is None else obs == self.prediction.stable


@runtime_checkable
class Observer(Protocol):
    """Sees a run: ``start`` once with the setup, ``step`` every iteration, ``end`` always."""

    def start(self, setup: ServoSetup) -> None: ...

    def step(self, record: StepRecord) -> None: ...

    def end(self, result: ServoResult) -> None: ...


# --- before moving ---------------------------------------------------------------------------
def prepare(
    rig: CameraRig,
    sensor: FeatureSensor,
    depth,
    law: LawConfig,
    rule: OutcomeRule,
    T_world_cam_star: np.ndarray,
    T_world_cam_start: np.ndarray,
    K_hat: Intrinsics | None = None,
) -> ServoSetup:
    """Teach s* at the desired pose, get ẑ*, predict, build the law (see the module doc).

    ``depth`` is a depth source, a distribution or a plain callable f(s, z) → ẑ. Raises a
    ConfigurationError (a project error) when s* cannot be taught or ẑ* is not usable.
    """
    source = as_depth_source(depth)
    T_star = as_transform(T_world_cam_star, "T_world_cam_star")
    T_start = as_transform(T_world_cam_start, "T_world_cam_start")
    K = rig.intrinsics
    K_hat = K if K_hat is None else K_hat
    frame = rig.reset(T_star, image=sensor.needs_image)
    if not bool(np.all(frame.in_view)):
        raise ConfigurationError(
            f"the target is not fully in view at the desired pose ({int(np.sum(frame.in_view))} "
            f"of {len(frame.in_view)} points visible)"
        )
    taught = sensor.teach(frame)
    if not taught.complete:
        raise ConfigurationError(
            "the sensor could not measure every desired point at the desired pose "
            f"({int(np.sum(taught.seen))} of {len(taught.seen)})"
        )
    p_star = readonly(taught.pixels)
    s_hat_star = readonly(pixels_to_normalized(p_star, K_hat.K))
    z_star = readonly(frame.depths)
    try:
        state = source.initial(s_hat_star, z_star)
        z_hat_star = readonly(as_depths(state.z_hat, len(z_star), "ẑ* (assumed desired depths)"))
        ibvs = law.at(s_hat_star, z_hat_star)
    except IBVSError as exc:
        raise ConfigurationError(f"{source.describe()}: {exc}") from exc
    prediction = predict_at(equilibrium_from_pixels(p_star, z_star, z_hat_star, K.K, K_hat.K))
    # the horizon follows the prediction: the dominant mode of λQ at the goal (λ = gain(0))
    rule = rule.with_prediction(prediction.eigenvalues, ibvs.gain(0.0), rig.control_period)
    return ServoSetup(
        K=K,
        K_hat=K_hat,
        T_world_cam_star=readonly(T_star),
        T_world_cam_start=readonly(T_start),
        p_star=p_star,
        p_star_exact=readonly(frame.pixels),
        z_star=z_star,
        s_hat_star=s_hat_star,
        z_hat_star=z_hat_star,
        prediction=prediction,
        law=ibvs,
        rule=rule,
        depth=source,
        depth_state=state,
        taught=taught,
        depth_description=source.describe(),
    )


# --- the loop ----------------------------------------------------------------------------------
@dataclass(eq=False)
class _Run:
    """The parts of one run, handed to the step function (the loop's working set)."""

    rig: CameraRig
    sensor: FeatureSensor
    source: DepthSource
    setup: ServoSetup
    rng: np.random.Generator
    cost: dict = field(default_factory=lambda: dict.fromkeys(STAGES, 0.0))
    needs_z: bool = False
    R_star_T: np.ndarray = field(default=None)
    t_star: np.ndarray = field(default=None)
    #: ŝ = p A + b: K̂⁻¹ as an affine map of pixel rows, computed once
    normalize: tuple = field(default=None)


@dataclass(frozen=True, eq=False)
class _Carry:
    """What one period hands to the next: the last measurement (tracking), the depth source's
    state, the twist the rig achieved (6,) and the measured camera motion T_prev_cur (4×4)."""

    previous: Measurement
    depth: DepthState
    applied: np.ndarray
    motion: np.ndarray


def _control(run: _Run, frame: Frame, meas: Measurement, carry: _Carry):
    """ŝ, the depth update and the law: (ŝ, depth state, ẑ used, command, law error)."""
    setup, depth = run.setup, carry.depth
    if not meas.complete:
        return None, depth, setup.z_hat_star, None, None
    s_hat = apply_normalizing_map(meas.pixels, run.normalize)
    try:
        if run.needs_z:
            z_true = np.maximum(frame.depths, 1e-6)
            dt = run.rig.control_period
            inp = DepthInput(s_hat, z_true, carry.applied, dt, frame.time, carry.motion)
            depth = run.source.update(depth, inp)
        z_hat = depth.z_hat if run.needs_z else setup.z_hat_star
        return s_hat, depth, z_hat, setup.law.compute(s_hat, z_hat), None
    except IBVSError as exc:
        return s_hat, depth, setup.z_hat_star, None, f"{type(exc).__name__}: {exc}"


def _judge(run: _Run, k: int, frame: Frame, meas: Measurement, command, law_error):
    """The true errors of frame k and the monitor's sample of them."""
    d = frame.pixels - run.setup.p_star_exact
    fe2 = (d * d).sum(axis=1)
    T = frame.T_world_cam
    t_err = run.R_star_T @ (T[:3, 3] - run.t_star)
    R_err = run.R_star_T @ T[:3, :3]
    v = _ZERO6 if command is None else command.v
    sample = MonitorSample(
        iteration=k,
        feature_error_px=math.sqrt(float(fe2.sum())),
        translation_error=math.sqrt(float(t_err @ t_err)),
        rotation_error=rotation_angle(R_err),
        twist_norm=vector_norm(v),
        min_depth=float(frame.points_cam[:, 2].min()),
        all_visible=meas.complete,
    )
    return np.sqrt(fe2), t_err, R_err, sample


def _step(run: _Run, k: int, frame: Frame, carry: _Carry, state: MonitorState) -> StepRecord:
    """One control period up to the verdict (the record the observers see)."""
    c, t0 = run.cost, time.perf_counter()
    meas = run.sensor.measure(frame, carry.previous, run.rng)
    t1 = time.perf_counter()
    s_hat, depth, z_hat, command, law_error = _control(run, frame, meas, carry)
    t2 = time.perf_counter()
    rig_cmd = None if command is None else run.rig.plan(frame, command.v)
    t3 = time.perf_counter()
    fe_i, t_err, R_err, sample = _judge(run, k, frame, meas, command, law_error)
    state = run.setup.rule.update(
        state,
        sample,
        law_failed=law_error is not None,
        joint_limit=rig_cmd is not None and rig_cmd.joint_limit,
        singular=rig_cmd is not None and rig_cmd.singular,
    )
    c["measure"] += t1 - t0
    c["control"] += t2 - t1
    c["plan"] += t3 - t2
    c["judge"] += time.perf_counter() - t3
    return StepRecord(
        iteration=k,
        frame=frame,
        measurement=meas,
        s_hat=s_hat,
        z_hat=z_hat,
        command=command,
        rig=rig_cmd,
        feature_error_px=fe_i,
        translation_error=t_err,
        R_error=R_err,
        sample=sample,
        state=state,
        law_error=law_error,
        depth=depth,
    )


def servo(
    rig: CameraRig,
    sensor: FeatureSensor,
    setup: ServoSetup,
    observers=(),
    *,
    seed: int = 0,
) -> ServoResult:
    """Run the loop from ``setup`` (with its depth source; see the module docstring)."""
    run = _Run(rig, sensor, setup.depth, setup, np.random.default_rng(seed))
    run.needs_z = setup.law.choice is not InteractionChoice.DESIRED
    run.R_star_T = setup.T_world_cam_star[:3, :3].T.copy()
    run.t_star = setup.T_world_cam_star[:3, 3].copy()
    run.normalize = normalizing_map(setup.K_hat.K)
    trace = _TraceBuilder()
    watchers = (trace, *observers)
    state, error, k = MonitorState(), None, -1
    t_start = time.perf_counter()
    try:
        for obs in watchers:
            obs.start(setup)
        frame = rig.reset(setup.T_world_cam_start, image=sensor.needs_image)
        carry = _Carry(setup.taught, setup.depth_state, _ZERO6, _EYE4)
        for k in range(setup.steps):
            rec = _step(run, k, frame, carry, state)
            state, error = rec.state, rec.law_error
            t0 = time.perf_counter()
            for obs in watchers:
                obs.step(rec)
            t1 = time.perf_counter()
            run.cost["observe"] += t1 - t0
            if state.outcome is not None:
                break
            last = frame.T_world_cam
            frame = rig.advance(rec.rig, image=sensor.needs_image)
            # the measured camera motion (the rig's calibrated poses), for a depth estimator
            motion = invert(last) @ frame.T_world_cam if run.needs_z else _EYE4
            carry = _Carry(rec.measurement, rec.depth, rec.rig.achieved, motion)
            run.cost["advance"] += time.perf_counter() - t1
    except KeyboardInterrupt:
        state, error = finish(state, Outcome.INTERRUPTED, max(k, 0)), "interrupted"
    except IBVSError as exc:
        state, error = finish(state, Outcome.ERROR, max(k, 0)), f"{type(exc).__name__}: {exc}"
    finally:
        result = _result(run, trace, state, error, t_start)
        _end_all(watchers, result)
    return result


def _result(run: _Run, trace: _TraceBuilder, state, error, t_start) -> ServoResult:
    loop_s = time.perf_counter() - t_start  # the loop itself, not the trace's assembly
    tr = trace.build(run.setup.n_points)
    state = run.setup.rule.final(state, tr.iterations, tr.feature_error_px)
    n = max(tr.iterations, 1)
    timings = {f"{key}_ms_per_step": 1e3 * val / n for key, val in run.cost.items()}
    timings["loop_ms_per_step"] = 1e3 * loop_s / n
    return ServoResult(state.outcome, state.outcome_iteration, state, run.setup, tr, timings, error)


def _end_all(watchers, result: ServoResult) -> None:
    """Call every observer's ``end`` even if one of them raises; re-raise the first error."""
    first = None
    for obs in watchers:
        try:
            obs.end(result)
        except BaseException as exc:  # closing must reach every observer
            first = first or exc
    if first is not None:
        raise first


def run_servo(
    rig: CameraRig,
    sensor: FeatureSensor,
    depth,
    law: LawConfig,
    rule: OutcomeRule,
    T_world_cam_star: np.ndarray,
    T_world_cam_start: np.ndarray,
    *,
    K_hat: Intrinsics | None = None,
    observers=(),
    seed: int = 0,
) -> ServoResult:
    """:func:`prepare` then :func:`servo`: the whole run in one call."""
    setup = prepare(rig, sensor, depth, law, rule, T_world_cam_star, T_world_cam_start, K_hat)
    return servo(rig, sensor, setup, observers, seed=seed)


def unserved(setup: ServoSetup, outcome: Outcome, message: str) -> ServoResult:
    """The result of a run that ended before its servo started (e.g. NOT_CERTIFIED): no
    iteration, the outcome at iteration 0 and its message."""
    state = finish(MonitorState(), outcome, 0)
    trace = _TraceBuilder().build(setup.n_points)
    return ServoResult(outcome, 0, state, setup, trace, {}, message)


class _TraceBuilder:
    """The observer that keeps the trace (the loop's own).

    Per step it keeps one tuple of the small arrays and numbers the :class:`Trace` is made of
    (the record's own, not copies: about 1 KB a step for 4 points), never the record, its frame
    or the frame's image, so a rendered run's memory does not grow with its images (0.9 MB
    each). They are stacked once, in :meth:`build`, as before."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.p_star = None

    def start(self, setup: ServoSetup) -> None:
        self.p_star = setup.p_star

    def step(self, record: StepRecord) -> None:
        f, cmd, rig = record.frame, record.command, record.rig
        self.rows.append(
            (
                f.time,
                record.sample.feature_error_px,
                record.measurement.pixels,
                record.translation_error,
                record.R_error,
                None if cmd is None else cmd.v,
                None if cmd is None else cmd.e,
                None if rig is None else rig.achieved,
                None if rig is None else rig.actuation,
                f.q,
                record.z_hat,
                f.depths,
            )
        )

    def end(self, result: ServoResult) -> None:
        pass

    def build(self, n: int) -> Trace:
        rows = self.rows
        k = len(rows)
        (time_, fe, pixels, t_err, R_err, v, e, achieved, act, q, z_hat, depths) = (
            zip(*rows) if rows else ((),) * 12
        )

        def stack(values, shape, absent=None):
            values = [absent if x is None else x for x in values]
            return readonly(np.array(values, dtype=float).reshape(k, *shape))

        m = 0 if not rows or q[0] is None else len(q[0])
        zeros_m = np.zeros(m)
        return Trace(
            time=stack(time_, ()),
            feature_error_px=stack(fe, ()),
            measured_error_px=stack([float(np.linalg.norm(p - self.p_star)) for p in pixels], ()),
            translation_error=stack(t_err, (3,)),
            rotation_error=readonly(so3_log_batch(stack(R_err, (3, 3)))),
            twist=stack(v, (6,), _ZERO6),
            achieved_twist=stack(achieved, (6,), _ZERO6),
            actuation=stack(act, (m,), zeros_m),
            q=stack(q, (m,), zeros_m),
            task_error=stack(e, (6,), _NAN6),
            z_hat=stack(z_hat, (n,)),
            depths=stack(depths, (n,)),
            pixels=stack(pixels, (n, 2)),
        )
