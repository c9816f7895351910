"""The one closed loop of every robot scenario: world (sim/) and brain (controllers/) joined.

Per control period::

    observe   render + extract (OpenCV), or exact projection ("ideal features": no rendering)
    ẑ(t)      the scenario's assumed depth distribution (CURRENT/MEAN only; DESIRED uses ẑ*)
    v         IBVS law v = −λ L̂⁺(ŝ − ŝ*) (eq. 6), camera twist in the optical frame
    q̇         damped least squares on the Pinocchio camera Jacobian (LOCAL = optical frame)
    step      MuJoCo holds q̇ for one period

Before moving, the run computes the **prediction** of the analysis at s = s* (eig(Q) for the
true depths z*, the assumed ẑ* and K̂; Routh–Hurwitz; the sufficient margin) and at the end sets
it beside the **observation** (a named :class:`controllers.outcome.Outcome`). Everything is
deterministic under the seed. The ``.rrd`` recording and the JSON summary are written even
when the run ends in an exception or Ctrl-C.

The desired features s* are taught by showing: the robot is put at the desired pose, the wrist
image is taken and the points are extracted (rendered mode), or projected exactly (ideal mode).
The controller sees ŝ = K̂⁻¹p with the estimated intrinsics K̂.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from controllers.camera import Intrinsics, pixels_to_normalized
from controllers.depth import (
    ConstantDepth,
    DepthDistribution,
    PerturbedDepth,
    ScaledDepth,
)
from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import ConstantGain, Gain, IBVSLaw, InteractionChoice, TwistLimit
from controllers.kinematics import (
    DLSConfig,
    PandaKinematics,
    inverse_kinematics,
    offset_pose,
    twist_to_joint_velocities,
)
from controllers.lie import pose_error
from controllers.outcome import (
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeCriteria,
    departure_iteration,
    finish,
    update,
)
from controllers.stability import StabilityVerdict, predict
from sim.perception import DetectionStatus, DotExtractor, Faults
from sim.robot_description import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    HAND_LINK,
    panda_urdf_path,
    share_dir,
)
from sim.scene import FINGER_OPENING, Q_READY, T_HAND_CAM, CameraConfig
from sim.targets import Target
from sim.world import World, WorldConfig

DEFAULT_OUT = Path("out")


@dataclass(frozen=True, eq=False)
class Scenario:
    """Everything that defines one robot experiment.

    target / T_world_target: what the camera looks at and where it stands;
    T_world_cam_star: the desired pose of the optical camera frame;
    depth: the assumed depth distribution ẑ; choice / gain / limit: the IBVS law;
    initial_translation (m) / initial_rotation (θu, rad): the start pose, expressed in the
    desired optical frame (the camera starts at T_world_cam* · [exp(θu), t]);
    intrinsics_factors: K̂ = K with (fx, fy, cx, cy) multiplied by these factors;
    noise_px: Gaussian pixel noise σ added to the measured points (seeded);
    expected: the outcome the scenario is meant to show (for summaries and tests);
    hold_convergence: see the field.
    """

    name: str
    description: str
    target: Target
    T_world_target: np.ndarray
    T_world_cam_star: np.ndarray
    depth: DepthDistribution
    choice: InteractionChoice = InteractionChoice.DESIRED
    gain: Gain = field(default_factory=lambda: ConstantGain(5.0))
    limit: TwistLimit = field(default_factory=lambda: TwistLimit(0.25, 0.6))
    #: the paper's start (§IV-C; signs as read from the extracted text, as the free camera)
    initial_translation: tuple[float, float, float] = (-0.001, -0.001, -0.001)
    initial_rotation: tuple[float, float, float] = tuple(
        math.radians(a) for a in (0.48, 0.96, 1.44)
    )
    intrinsics_factors: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    noise_px: float = 0.0
    camera: CameraConfig = field(default_factory=lambda: CameraConfig(fovy_deg=45.0))
    control_period: float = 0.02
    steps: int = 600
    criteria: OutcomeCriteria = field(default_factory=OutcomeCriteria)
    dls: DLSConfig = field(default_factory=lambda: DLSConfig(joint_limit_margin=0.05))
    expected: Outcome | None = None
    #: Run the whole horizon: convergence counts only if it still holds at the last step (a
    #: locally unstable equilibrium first *looks* converged: the unstable mode starts tiny).
    hold_convergence: bool = False
    #: Tolerances with rendered features (px, m, rad, twist): detection noise sets a floor that
    #: the ideal-feature tolerances (convergence, and the dead twist of a stall) never reach.
    rendered_tolerance: tuple[float, float, float, float] = (0.5, 1e-3, math.radians(0.05), 1e-4)


@dataclass(frozen=True)
class RunOptions:
    """Command-line choices common to every scenario."""

    out: Path = DEFAULT_OUT
    steps: int | None = None
    seed: int = 0
    ideal_features: bool = False
    record: bool = True
    #: log from a worker thread (True) or in the control loop itself (False)
    record_threaded: bool = True
    #: log the wrist image every this many steps (JPEG)
    image_every: int = 2
    noise_px: float | None = None
    quiet: bool = False


@dataclass(frozen=True, eq=False)
class Trace:
    """Per-iteration series of a run (arrays over iterations)."""

    feature_error_px: np.ndarray  # (k,) ‖s − s*‖
    translation_error: np.ndarray  # (k, 3) m, camera in the desired camera frame
    rotation_error: np.ndarray  # (k, 3) θu rad
    twist: np.ndarray  # (k, 6) commanded (ν, ω), optical frame
    qdot: np.ndarray  # (k, 7) commanded joint velocities
    q: np.ndarray  # (k, 7) joint positions at which each step was observed
    task_error_norm: np.ndarray  # (k,) ‖e‖


@dataclass(frozen=True, eq=False)
class RunResult:
    scenario: str
    outcome: Outcome
    outcome_iteration: int | None
    iterations: int
    prediction: StabilityVerdict
    trace: Trace
    summary: dict
    rrd_path: Path | None
    json_path: Path


@dataclass(frozen=True, eq=False)
class Setup:
    """What a run fixes before moving: intrinsics, the taught s*, depths and the prediction."""

    steps: int
    noise_px: float
    K: Intrinsics
    K_hat: Intrinsics
    p_star: np.ndarray  # desired points (pixels), taught at the desired pose
    z_star: np.ndarray  # true desired depths (m)
    z_hat_star: np.ndarray  # assumed desired depths (m)
    prediction: StabilityVerdict


def build_kinematics() -> PandaKinematics:
    """Pinocchio model of the same example-robot-data URDF as the scene, camera frame added."""
    return PandaKinematics.from_urdf(
        panda_urdf_path(),
        share_dir(),
        T_HAND_CAM,
        ARM_JOINT_NAMES,
        HAND_LINK,
        {name: FINGER_OPENING for name in FINGER_JOINT_NAMES},
    )


def _estimated_intrinsics(K: Intrinsics, factors) -> Intrinsics:
    fx, fy, cx, cy = factors
    return K.scaled(fx=fx, fy=fy, cx=cx, cy=cy)


def _measure(image, proj, extractor, previous, noise_px, rng):
    """The measured points: (pixels (n, 2), seen (n,), detection or None).

    Ideal features (``extractor`` None): the exact projection ``proj`` plus optional Gaussian
    noise. Otherwise render + OpenCV, tracking from the ``previous`` detection.
    """
    if extractor is None:
        px = np.array(proj.pixels)
        if noise_px > 0:
            px = px + rng.normal(0.0, noise_px, px.shape)
        return px, np.array(proj.in_view), None
    det = extractor.detect(image, previous, rng=rng)
    if det.status is DetectionStatus.UNMATCHED:
        return det.pixels, np.zeros(len(det.pixels), bool), det
    return np.array(det.pixels), np.array(det.seen), det


def _fmt_vec(v, scale=1.0, nd=3) -> str:
    return "(" + ", ".join(f"{scale * x:+.{nd}f}" for x in v) + ")"


def run(scn: Scenario, opts: RunOptions = RunOptions()) -> RunResult:
    """Run one scenario; writes ``<out>/<name>.rrd`` (if recording) and ``<out>/<name>.json``."""
    steps = scn.steps if opts.steps is None else int(opts.steps)
    if steps < 1:
        raise ConfigurationError(f"steps must be ≥ 1, got {steps}")
    noise_px = scn.noise_px if opts.noise_px is None else float(opts.noise_px)
    criteria = replace(scn.criteria, max_iterations=steps)
    if not opts.ideal_features:
        px, m, rad, twist = scn.rendered_tolerance
        criteria = replace(
            criteria,
            feature_tol_px=max(criteria.feature_tol_px, px),
            translation_tol=max(criteria.translation_tol, m),
            rotation_tol=max(criteria.rotation_tol, rad),
            twist_dead=max(criteria.twist_dead, twist),
        )
    say = (lambda *a: None) if opts.quiet else print
    out = Path(opts.out)
    out.mkdir(parents=True, exist_ok=True)
    timings = {"setup_s": 0.0}
    t_setup = time.perf_counter()

    # --- robot at the desired pose: teach s* by showing ---------------------------------
    kin = build_kinematics()
    q_star = inverse_kinematics(kin, scn.T_world_cam_star, Q_READY)
    T_start = offset_pose(scn.T_world_cam_star, scn.initial_translation, scn.initial_rotation)
    q0 = inverse_kinematics(kin, T_start, q_star)
    world = World(
        WorldConfig(
            target=scn.target,
            T_world_target=scn.T_world_target,
            q0=q_star,
            camera=scn.camera,
            control_period=scn.control_period,
            seed=opts.seed,
        )
    )
    K = world.intrinsics
    K_hat = _estimated_intrinsics(K, scn.intrinsics_factors)
    obs_star = world.reset(q_star, render=not opts.ideal_features)
    proj_star = world.project_target()
    z_star = np.array(proj_star.depths)
    rng = np.random.default_rng(opts.seed)
    if opts.ideal_features:
        p_star = np.array(proj_star.pixels)
        extractor = None
    else:
        extractor = DotExtractor(
            proj_star.pixels,
            (scn.camera.width, scn.camera.height),
            faults=Faults(noise_std_px=noise_px),
        )
        det = extractor.detect(obs_star.image, None, rng=np.random.default_rng(opts.seed + 1))
        if not det.ok:
            raise IBVSError(
                f"could not extract the desired points at the desired pose: {det.status}"
            )
        p_star = np.array(det.pixels)
    s_hat_star = pixels_to_normalized(p_star, K_hat.K)
    z_hat_star = scn.depth.assumed_depths(s_hat_star, z_star)
    prediction = predict(p_star, z_star, z_hat_star, K.K, K_hat.K)
    law = IBVSLaw(s_hat_star, z_hat_star, choice=scn.choice, gain=scn.gain, limit=scn.limit)
    needs_z_hat = scn.choice is not InteractionChoice.DESIRED

    say(f"== {scn.name}: {scn.description}")
    say(
        f"   depth: {scn.depth.describe()} | L̂: {scn.choice.value} | "
        f"features: {'ideal projection' if opts.ideal_features else 'rendered + OpenCV'}"
        f"{f' + σ={noise_px:g} px noise' if noise_px else ''} | "
        f"K̂/K = {scn.intrinsics_factors} | seed {opts.seed}"
    )
    say(f"   true desired depths z* = {_fmt_vec(z_star)} m, assumed ẑ* = {_fmt_vec(z_hat_star)} m")
    say("   " + prediction.summary().replace("\n", "\n   "))

    # --- recording ------------------------------------------------------------------------
    recorder = None
    rrd_path = out / f"{scn.name}.rrd" if opts.record else None
    if rrd_path is not None:
        # imported here: runs without a recording do not load Rerun
        from scenarios.recording import RunRecorder, StepLog, robot_mesh_parts

        recorder = RunRecorder(
            rrd_path,
            app_id="ibvs_depth_robustness",
            recording_name=scn.name,
            threaded=opts.record_threaded,
            image_every=opts.image_every,
            target_plate=(scn.T_world_target, scn.target.plate_size),
            K=K.K,
            width=scn.camera.width,
            height=scn.camera.height,
            s_star_pixels=p_star,
            target_points_world=scn.target.points_in(scn.T_world_target),
            joint_names=ARM_JOINT_NAMES,
            mesh_parts=robot_mesh_parts(panda_urdf_path(), share_dir()),
            eigenvalues=prediction.eigenvalues,
            summary_text=_markdown(scn, prediction, None, None, None),
        )
    links = tuple(sorted({p.link for p in recorder.mesh_parts})) if recorder else ()

    # --- the loop ---------------------------------------------------------------------------
    obs = world.reset(q0, render=not opts.ideal_features)
    detection = None
    state = MonitorState()
    tr_fe, tr_t, tr_r, tr_v, tr_qd, tr_e, tr_q = [], [], [], [], [], [], []
    cost = dict.fromkeys(("render", "extract", "control", "kinematics", "physics", "record"), 0.0)
    timings["setup_s"] = time.perf_counter() - t_setup
    interrupted = False
    error_text = None
    k = 0
    t_loop = time.perf_counter()
    try:
        for k in range(steps):
            t0 = time.perf_counter()
            # the exact projection: true depths (evaluation, oracle distributions), ideal features
            proj = world.project_target()
            pixels, seen, detection = _measure(obs.image, proj, extractor, detection, noise_px, rng)
            t1 = time.perf_counter()
            t_err, r_err = pose_error(scn.T_world_cam_star, obs.T_world_cam)
            diff = np.where(seen[:, None], pixels - p_star, np.nan)
            fe_i = np.linalg.norm(diff, axis=1)
            fe = float(np.sqrt(np.nansum(fe_i**2))) if seen.any() else math.nan
            v = np.zeros(6)
            qdot = np.zeros(7)
            e_norm = math.nan
            if seen.all():
                s_hat = pixels_to_normalized(pixels, K_hat.K)
                z_hat = (
                    scn.depth.assumed_depths(s_hat, np.maximum(proj.depths, 1e-6))
                    if needs_z_hat
                    else None
                )
                cmd = law.compute(s_hat, z_hat)
                v, e_norm = cmd.v, float(np.linalg.norm(cmd.e))
                t2 = time.perf_counter()
                res = twist_to_joint_velocities(kin, obs.q, v, scn.dls, dt=scn.control_period)
                qdot = np.array(res.qdot)
                t3 = time.perf_counter()
                cost["control"] += t2 - t1
                cost["kinematics"] += t3 - t2
            else:
                t3 = time.perf_counter()
            sample = MonitorSample(
                iteration=k,
                feature_error_px=fe,
                translation_error=float(np.linalg.norm(t_err)),
                rotation_error=float(np.linalg.norm(r_err)),
                twist_norm=float(np.linalg.norm(v)),
                min_depth=float(np.min(proj.depths)),
                all_visible=bool(seen.all()),
            )
            state = update(state, sample, criteria)
            if scn.hold_convergence and state.outcome is Outcome.CONVERGED:
                state = replace(state, outcome=None, outcome_iteration=None)
            if state.outcome is None and seen.all():
                if res.position_clamped:
                    state = finish(state, Outcome.JOINT_LIMIT, k)
                elif res.singular and res.sigma_min < 1e-3:
                    state = finish(state, Outcome.SINGULAR, k)
            tr_fe.append(fe)
            tr_t.append(t_err)
            tr_r.append(r_err)
            tr_v.append(v)
            tr_qd.append(qdot)
            tr_q.append(obs.q)
            tr_e.append(e_norm)
            if recorder is not None:
                recorder.log_step(
                    StepLog(
                        iteration=k,
                        time=obs.time,
                        pixels=pixels,
                        seen=seen,
                        feature_error_px=fe_i,
                        twist=v,
                        qdot=qdot,
                        pose_translation=t_err,
                        pose_rotation=r_err,
                        T_world_cam=np.array(obs.T_world_cam),
                        link_poses=kin.link_poses(obs.q, links),
                        image=obs.image,
                    )
                )
            t4 = time.perf_counter()
            cost["record"] += t4 - t3
            if state.outcome is not None:
                break
            cost["extract"] += t1 - t0
            obs = world.step(qdot)
            t5 = time.perf_counter()
            if not opts.ideal_features:
                obs = replace(obs, image=world.render_wrist())
            cost["physics"] += t5 - t4
            cost["render"] += time.perf_counter() - t5
    except KeyboardInterrupt:
        interrupted = True
        error_text = "interrupted (Ctrl-C)"
    except IBVSError as exc:
        error_text = f"{type(exc).__name__}: {exc}"
        state = finish(state, Outcome.DIVERGED, k)
    finally:
        iterations = len(tr_fe)
        timings["loop_ms_per_step"] = 1e3 * (time.perf_counter() - t_loop) / max(iterations, 1)
        if scn.hold_convergence and state.outcome in (None, Outcome.ITERATION_CAP):
            if state.converged_run >= criteria.dwell and error_text is None and not interrupted:
                first = iterations - state.converged_run + criteria.dwell - 1
                state = replace(state, outcome=Outcome.CONVERGED, outcome_iteration=first)
        if state.outcome is None:
            state = finish(state, Outcome.ITERATION_CAP, max(iterations - 1, 0))
        trace = Trace(
            feature_error_px=np.asarray(tr_fe, float),
            translation_error=np.asarray(tr_t, float).reshape(-1, 3),
            rotation_error=np.asarray(tr_r, float).reshape(-1, 3),
            twist=np.asarray(tr_v, float).reshape(-1, 6),
            qdot=np.asarray(tr_qd, float).reshape(-1, 7),
            q=np.asarray(tr_q, float).reshape(-1, 7),
            task_error_norm=np.asarray(tr_e, float),
        )
        timings.update(
            {f"{key}_ms_per_step": 1e3 * val / max(iterations, 1) for key, val in cost.items()}
        )
        setup = Setup(steps, noise_px, K, K_hat, p_star, z_star, z_hat_star, prediction)
        summary = _summary(scn, opts, setup, state, trace, timings, interrupted, error_text)
        json_path = out / f"{scn.name}.json"
        json_path.write_text(json.dumps(summary, indent=1))
        if recorder is not None:
            recorder.close(_markdown(scn, prediction, state, trace, error_text))
        world.close()
    say(_console_summary(summary))
    if interrupted:
        raise KeyboardInterrupt
    return RunResult(
        scenario=scn.name,
        outcome=state.outcome,
        outcome_iteration=state.outcome_iteration,
        iterations=iterations,
        prediction=prediction,
        trace=trace,
        summary=summary,
        rrd_path=rrd_path,
        json_path=json_path,
    )


def observed_stable(outcome: Outcome) -> bool | None:
    """Whether an outcome shows local stability (None: the run says nothing about it)."""
    if outcome is Outcome.CONVERGED:
        return True
    if outcome in (Outcome.DIVERGED, Outcome.LOCAL_MINIMUM, Outcome.FEATURES_LOST):
        return False
    return None


def _final(trace: Trace, key: str) -> float:
    arr = getattr(trace, key)
    if len(arr) == 0:
        return math.nan
    last = arr[-1]
    return float(np.linalg.norm(last)) if np.ndim(last) else float(last)


def _summary(scn, opts, setup: Setup, state, trace, timings, interrupted, error_text) -> dict:
    fe = trace.feature_error_px
    finite = fe[np.isfinite(fe)]
    observed = observed_stable(state.outcome)
    return {
        "scenario": scn.name,
        "description": scn.description,
        "options": {
            "steps": setup.steps,
            "seed": opts.seed,
            "ideal_features": opts.ideal_features,
            "noise_px": setup.noise_px,
            "control_period_s": scn.control_period,
            "interaction": scn.choice.value,
            "gain": repr(scn.gain),
            "depth": scn.depth.describe(),
            "intrinsics_factors": list(scn.intrinsics_factors),
            "initial_translation_m": list(scn.initial_translation),
            "initial_rotation_deg": [math.degrees(a) for a in scn.initial_rotation],
        },
        "K": setup.K.K.tolist(),
        "K_hat": setup.K_hat.K.tolist(),
        "s_star_pixels": setup.p_star.tolist(),
        "z_star": setup.z_star.tolist(),
        "z_hat_star": setup.z_hat_star.tolist(),
        "prediction": setup.prediction.to_dict(),
        "outcome": state.outcome.value,
        "outcome_iteration": state.outcome_iteration,
        "expected": None if scn.expected is None else scn.expected.value,
        "iterations": len(fe),
        "observed_stable": observed,
        "prediction_agrees": None if observed is None else (observed == setup.prediction.stable),
        "feature_error_px": {
            "initial": float(finite[0]) if len(finite) else None,
            "min": float(finite.min()) if len(finite) else None,
            "min_iteration": int(np.nanargmin(fe)) if len(finite) else None,
            "at_100": float(fe[100]) if len(fe) > 100 else None,
            "final": float(fe[-1]) if len(fe) else None,
        },
        "departure_iteration": departure_iteration(np.linalg.norm(trace.translation_error, axis=1)),
        "final_translation_error_mm": 1e3 * _final(trace, "translation_error"),
        "final_rotation_error_deg": math.degrees(_final(trace, "rotation_error")),
        "final_twist_norm": _final(trace, "twist"),
        "interrupted": interrupted,
        "error": error_text,
        "timings": timings,
    }


def _console_summary(s: dict) -> str:
    fe = s["feature_error_px"]
    agree = {True: "AGREES", False: "DISAGREES", None: "n/a"}[s["prediction_agrees"]]

    def f(x, fmt=".3g"):
        return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)

    return "\n".join(
        [
            f"   observed: {s['outcome'].upper()} at iteration {s['outcome_iteration']} "
            f"(of {s['iterations']} run, expected: {s['expected']})",
            f"   ‖s − s*‖: initial {f(fe['initial'])} px, min {f(fe['min'])} px "
            f"(it. {fe['min_iteration']}), at 100 {f(fe['at_100'])} px, final {f(fe['final'])} px",
            f"   final camera error: {f(s['final_translation_error_mm'])} mm, "
            f"{f(s['final_rotation_error_deg'])}°; final ‖v‖ {f(s['final_twist_norm'])}",
            f"   prediction {'STABLE' if s['prediction']['stable'] else 'UNSTABLE'} vs observation "
            f"{s['outcome']}: {agree}" + (f"  [{s['error']}]" if s["error"] else ""),
        ]
    )


def _markdown(scn, prediction, state, trace, error_text) -> str:
    """The recording's summary: the observation first (once known), then the prediction."""
    lines = [f"# {scn.name}", "", scn.description, ""]
    if state is not None:
        observed = observed_stable(state.outcome)
        agree = {True: "agrees", False: "DISAGREES", None: "n/a"}[
            None if observed is None else observed == prediction.stable
        ]
        fe = trace.feature_error_px
        lines += [
            "## Observation",
            "",
            f"- outcome: **{state.outcome.value}** at iteration {state.outcome_iteration}",
            f"- ‖s − s*‖ final: {fe[-1]:.3g} px (min {np.nanmin(fe):.3g} px)"
            if len(fe) and np.isfinite(fe).any()
            else "- no features",
            f"- prediction ({'stable' if prediction.stable else 'UNSTABLE'}) vs observation: "
            f"**{agree}**",
            "",
        ]
        if error_text:
            lines.insert(-1, f"- error: {error_text}")
    lines += ["## Prediction (analysis at s = s*)", "", "```", prediction.summary(), "```"]
    return "\n".join(lines)


# --- command line -----------------------------------------------------------------------------
def argument_parser(description: str, default_steps: int) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default: out/)")
    p.add_argument("--steps", type=int, default=default_steps, help="iteration cap")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    p.add_argument(
        "--ideal-features",
        action="store_true",
        help="exact projection instead of rendering + OpenCV (fast)",
    )
    p.add_argument("--no-record", action="store_true", help="do not write the .rrd recording")
    p.add_argument("--noise", type=float, default=None, help="Gaussian pixel noise σ (px)")
    p.add_argument(
        "--image-every",
        type=int,
        default=2,
        help="record the wrist image every N steps (default 2)",
    )
    g = p.add_argument_group("what-if overrides of the scenario (the question of the paper)")
    g.add_argument(
        "--constant-depth", type=float, metavar="Z", help="assume every point at Z m (ẑ_i = Z)"
    )
    g.add_argument(
        "--depth-scale",
        type=float,
        metavar="C",
        help="assume c × the true depths (never changes stability, §III-A.2)",
    )
    g.add_argument(
        "--depth-error",
        type=float,
        metavar="D",
        help="assume the true depths with a seeded per-point error |ε_i| ≤ D",
    )
    g.add_argument("--gain", type=float, metavar="λ", help="constant gain λ (1/s)")
    g.add_argument(
        "--interaction",
        choices=[c.value for c in InteractionChoice],
        help="which L̂: desired, current or mean",
    )
    g.add_argument(
        "--intrinsics",
        type=float,
        nargs=4,
        metavar=("FX", "FY", "CX", "CY"),
        help="K̂ = K with fx, fy, cx, cy multiplied by these factors",
    )
    return p


def apply_overrides(scn: Scenario, args: argparse.Namespace) -> Scenario:
    """The scenario with the command line's what-if overrides (all optional)."""
    changes: dict = {}
    depths = [
        a
        for a in ("constant_depth", "depth_scale", "depth_error")
        if getattr(args, a, None) is not None
    ]
    if len(depths) > 1:
        raise ConfigurationError(f"choose one depth override, got {depths}")
    if getattr(args, "constant_depth", None) is not None:
        changes["depth"] = ConstantDepth(args.constant_depth)
    if getattr(args, "depth_scale", None) is not None:
        changes["depth"] = ScaledDepth(args.depth_scale)
    if getattr(args, "depth_error", None) is not None:
        changes["depth"] = PerturbedDepth.draw(scn.target.n_points, args.depth_error, args.seed)
    if getattr(args, "gain", None) is not None:
        changes["gain"] = ConstantGain(args.gain)
    if getattr(args, "interaction", None) is not None:
        changes["choice"] = InteractionChoice.parse(args.interaction)
    if getattr(args, "intrinsics", None) is not None:
        changes["intrinsics_factors"] = tuple(float(f) for f in args.intrinsics)
    if changes:
        changes["expected"] = None  # what the scenario was meant to show no longer applies
    return replace(scn, **changes)


def options_from_args(args: argparse.Namespace) -> RunOptions:
    return RunOptions(
        out=args.out,
        steps=args.steps,
        seed=args.seed,
        ideal_features=args.ideal_features,
        record=not args.no_record,
        noise_px=args.noise,
        image_every=args.image_every,
    )


def main(scenarios: Callable[[], list[Scenario]], description: str, argv=None) -> int:
    """The ``main()`` of a scenario script: parse options, run each scenario, exit status 0."""
    probe = scenarios()
    parser = argument_parser(description, probe[0].steps)
    parser.add_argument(
        "--only", choices=[s.name for s in probe], default=None, help="run only this scenario"
    )
    args = parser.parse_args(argv)
    opts = options_from_args(args)
    try:
        selected = [apply_overrides(s, args) for s in probe if args.only in (None, s.name)]
    except IBVSError as exc:
        parser.error(str(exc))
    recordings = []
    for scn in selected:
        try:
            res = run(scn, opts)
        except IBVSError as exc:  # bad set-up (e.g. an unreachable pose): say it, no traceback
            print(f"{parser.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 2
        print(f"   → {res.json_path}" + (f", {res.rrd_path}" if res.rrd_path else ""))
        if res.rrd_path is not None:
            recordings.append(str(res.rrd_path))
    if recordings:
        print(
            f"Open the recording{'s' if len(recordings) > 1 else ''} with:  uv run rerun "
            + " ".join(recordings)
        )
    return 0
