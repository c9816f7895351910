"""The sections of a scenario file (:mod:`scenarios.core.scenario_file`), one reader each.

Every reader takes the file's section (or the top table, for a section it opens itself) as a
:class:`scenarios.core.scenario_file.Table` and returns what the section gives the
:class:`Scenario`: the file's units (mm, degrees, mm/s) become the Scenario's (m, radians, m/s);
an absent key takes the Scenario default. ``paper`` is (the paper layout, the case name) of a
``kind = "paper"`` target, None otherwise.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from controllers.depth import (
    ConstantDepth,
    ExactDepth,
    ExplicitDepth,
    MeanDepth,
    PerturbedDepth,
    PlanarDepth,
    ScaledDepth,
)
from controllers.errors import ConfigurationError, IBVSError
from controllers.ibvs import AdaptiveGain, ConstantGain, InteractionChoice, TwistLimit
from controllers.lie import invert, make_transform
from controllers.outcome import OutcomeCriteria
from scenarios.core.file_values import (
    as_boolean,
    as_integer,
    as_rows,
    as_vector,
    is_finite,
    is_positive,
)
from scenarios.core.scenario import Scenario

if TYPE_CHECKING:
    from scenarios.core.scenario_file import Table

#: Each coordinate's bound: eye_m within 10 m of the robot's base (the world origin), the start
#: within 2 m (the Panda's workspace is under 2 m across) and a half-turn (θu) of the desired pose.
EYE_BOUND_M, START_BOUND_MM, START_BOUND_DEG = 10.0, 2000.0, 180.0
_PITCH = "a number in (-90, 90) (degrees; straight down or up has no image up)"

#: [target] kind → its keys.
TARGET_KEYS = {
    "paper": ("kind", "case"),
    "planar_dots": (
        "kind",
        "layout_m",
        "dot_radius_m",
        "plate_size_m",
        "distance_m",
        "normal_theta_deg",
        "normal_phi_deg",
        "roll_deg",
    ),
    "posts": ("kind", "points_camera_m", "dot_radius_m", "plate_offset_m"),
}
#: [depth] model → its keys (besides ``model``).
DEPTH_KEYS = {
    "exact": (),
    "constant": ("value_m",),
    "mean": (),
    "scaled": ("scale",),
    "planar": ("theta_deg", "phi_deg", "distance_m"),
    "perturbed": ("bound", "seed", "errors"),
    "explicit": ("values_m",),
    "paper": (),
}
#: [criteria] key → (OutcomeCriteria field, unit conversion, check, what is expected)
_CRITERIA = {
    "feature_tol_px": ("feature_tol_px", float, lambda v: v > 0, "a number > 0"),
    "translation_tol_m": ("translation_tol", float, lambda v: v > 0, "a number > 0"),
    "rotation_tol_deg": ("rotation_tol", math.radians, lambda v: v > 0, "a number > 0"),
    "twist_dead": ("twist_dead", float, lambda v: v > 0, "a number > 0"),
    "divergence_factor": ("divergence_factor", float, lambda v: v > 1, "a number > 1"),
    "divergence_floor_px": ("divergence_floor_px", float, lambda v: v > 0, "a number > 0"),
    "max_translation_m": ("max_translation", float, lambda v: v > 0, "a number > 0"),
    "min_depth_m": ("min_depth", float, lambda v: v >= 0, "a number ≥ 0"),
    "decide_factor": ("decide_factor", float, lambda v: v > 1, "a number > 1"),
}
#: The keys of [criteria].
CRITERIA_KEYS = (*_CRITERIA, "dwell", "hold_to_end", "rendered_tolerance")
_GAIN_EXPECTED = "a number > 0 or a table {lambda_0, lambda_inf, slope}"
_FAULT_KEYS = (
    "drop_rate",
    "occlusion_rate",
    "occlusion_frames",
    "latency_frames",
    "outlier_rate",
    "outlier_px",
    "joint_velocity_limit_rad_s",
)
_ESTIMATION_KEYS = (
    "method",
    "max_motion_mm",
    "speed_mm_s",
    "check_every",
    "min_views",
    "alpha",
    "image_margin_px",
)


def _default(name: str):
    """The :class:`Scenario` default of field ``name``."""
    f = Scenario.__dataclass_fields__[name]
    return f.default_factory() if callable(f.default_factory) else f.default


def _build(t: Table, make: Callable):
    """``make()``, its IBVSError as a ConfigurationError naming the file and the section."""
    try:
        return make()
    except IBVSError as exc:
        raise ConfigurationError(f"{t.source}: [{t.where}]: {exc}") from None


def read_desired(top: Table) -> np.ndarray:
    """[desired] eye_m (m), pitch_deg (°) → the desired pose (sim.scene.default_T_world_cam)."""
    from sim.scene import DEFAULT_CAMERA_EYE, DEFAULT_CAMERA_PITCH_DEG, default_T_world_cam

    t = top.table("desired", ("eye_m", "pitch_deg"))
    eye = t.bounded("eye_m", 3, EYE_BOUND_M, "m, world frame", tuple(DEFAULT_CAMERA_EYE.tolist()))
    pitch = t.number("pitch_deg", DEFAULT_CAMERA_PITCH_DEG, lambda v: -90 < v < 90, _PITCH)
    return _build(t, lambda: default_T_world_cam(np.array(eye), pitch))


def planar_pose(distance: float, theta: float = 0.0, phi: float = 0.0, roll: float = 0.0):
    """T_cam_target of a planar target whose centre is ``distance`` m along the optical axis and
    whose plane normal in the camera frame is n(θ, φ) = (cos θ sin φ, sin θ sin φ, cos φ)
    (section IV-A; angles in radians); ``roll`` turns the camera about its optical axis as in
    :func:`sim.targets.T_target_cam_facing` (θ = φ = 0: the inverse of that pose)."""

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    c, s = math.cos(phi), math.sin(phi)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    R = rz(theta) @ ry @ rz(-roll) @ np.diag([1.0, -1.0, -1.0])
    return make_transform(R, [0.0, 0.0, distance])


def read_target(t: Table):
    """[target] (keys of its kind, :data:`TARGET_KEYS`; lengths in m, angles in degrees) →
    (the target, T_cam_target: its pose in the desired optical frame, ``paper``)."""
    from sim.targets import Target, planar_dot_target

    kind = t.data["kind"]
    if kind == "paper":
        from controllers.paper import load_paper_layout

        case = t.choice("case", ("stable", "unstable"))
        layout = load_paper_layout()
        P = layout.case(case).points_camera(layout.s_star)
        target = Target.from_camera_points(P, name="paper_posts")
        return target, invert(target.T_target_cam_reference), (layout, case)
    radius_expected = "a number > 0 (m)"
    if kind == "posts":
        P = t.take(
            "points_camera_m",
            lambda v: as_rows(v, 3),
            "a list of ≥ 3 points [x, y, z] (m, desired optical frame) with z > 0",
        )
        if np.any(P[:, 2] <= 0):
            raise t.error("points_camera_m", "points in front of the camera (every z > 0)")
        radius = t.number("dot_radius_m", 0.012, is_positive, radius_expected)
        offset = t.number("plate_offset_m", 0.03, is_positive, radius_expected)
        target = _build(t, lambda: Target.from_camera_points(P, radius=radius, plate_offset=offset))
        return target, invert(target.T_target_cam_reference), None
    layout = t.take("layout_m", lambda v: as_rows(v, 2), "a list of ≥ 3 points [x, y] (m)", None)
    radius = t.number("dot_radius_m", 0.015, is_positive, radius_expected)
    plate = t.numbers("plate_size_m", 2, (0.32, 0.32), is_positive, "numbers > 0 (m)")
    distance = t.number("distance_m", ok=is_positive, expected="a number > 0 (m)")
    theta, phi, roll = (
        math.radians(t.number(k, 0.0, is_finite, "a finite number (degrees)"))
        for k in ("normal_theta_deg", "normal_phi_deg", "roll_deg")
    )
    target = _build(t, lambda: planar_dot_target(layout, radius=radius, plate_size=plate))
    return target, planar_pose(distance, theta, phi, roll), None


def read_camera(top: Table, paper):
    """[camera] width_px, height_px (px), fovy_deg (degrees) → the CameraConfig (default: the
    paper layout's camera for a paper target, else the Scenario's)."""
    from sim.scene import CameraConfig

    t = top.table("camera", ("width_px", "height_px", "fovy_deg"))
    if paper is not None:
        w, h, fovy = paper[0].image
        default = CameraConfig(width=int(w), height=int(h), fovy_deg=float(fovy))
    else:
        default = _default("camera")
    size, px = "an integer in [16, 4096]", lambda v: as_integer(v, 16, 4096)
    return CameraConfig(
        width=t.take("width_px", px, size, default.width),
        height=t.take("height_px", px, size, default.height),
        fovy_deg=t.number(
            "fovy_deg", default.fovy_deg, lambda v: 1 < v < 150, "a number in (1, 150)"
        ),
    )


def read_depth(t: Table, n: int, paper):
    """[depth] (keys of its model, :data:`DEPTH_KEYS`; lengths in m, angles in degrees) → the
    assumed depth model ẑ (``n``: the target's number of points)."""
    model = t.data["model"]
    meters = "a number > 0 (m)"
    degrees = "a finite number (degrees)"
    if model == "exact":
        return ExactDepth()
    if model == "mean":
        return MeanDepth()
    if model == "constant":
        return ConstantDepth(t.number("value_m", ok=is_positive, expected=meters))
    if model == "scaled":
        return ScaledDepth(t.number("scale", ok=is_positive, expected="a number > 0"))
    if model == "planar":
        return PlanarDepth(
            math.radians(t.number("theta_deg", ok=is_finite, expected=degrees)),
            math.radians(t.number("phi_deg", ok=is_finite, expected=degrees)),
            t.number("distance_m", 1.0, is_positive, meters),
        )
    if model == "explicit":
        expected = f"a list of {n} numbers > 0 (m), one per target point"
        return ExplicitDepth(t.take("values_m", lambda v: as_vector(v, n, is_positive), expected))
    if model == "perturbed":
        return _perturbed(t, n)
    if paper is None:
        raise t.error("model", 'a [target] of kind "paper" for the model "paper"')
    layout, case = paper
    z_hat = layout.case(case).z_hat
    if np.all(z_hat == z_hat[0]):
        return ConstantDepth(float(z_hat[0]))
    return ExplicitDepth(tuple(float(z) for z in z_hat))


def _perturbed(t: Table, n: int) -> PerturbedDepth:
    """ẑ_i = (1 + ε_i) z_i: ε given (``errors``) or drawn (``bound``, ``seed``)."""
    if t.has("errors"):
        for key in ("bound", "seed"):
            if t.has(key):
                raise t.error(key, "no bound or seed with errors = [...] (give one or the other)")
        expected = f"a list of {n} numbers > -1, one per target point"
        errors = t.take("errors", lambda v: as_vector(v, n, lambda e: e > -1), expected)
        return PerturbedDepth(errors)
    bound = t.number("bound", ok=lambda v: 0 <= v < 1, expected="a number in [0, 1) (or errors)")
    seed = t.take("seed", lambda v: as_integer(v, 0), "an integer ≥ 0", 0)
    return PerturbedDepth.draw(n, bound, seed)


def read_law(top: Table) -> dict:
    """[law] interaction, gain (1/s), max_linear_m_s (m/s), max_angular_rad_s (rad/s) → the
    Scenario's ``choice``, ``gain`` and ``limit``."""
    t = top.table("law", ("interaction", "gain", "max_linear_m_s", "max_angular_rad_s"))
    choices = tuple(c.value for c in InteractionChoice)
    out = {"choice": InteractionChoice(t.choice("interaction", choices, "desired"))}
    if t.has("gain"):
        out["gain"] = _gain(t)
    limit = _default("limit")
    rate = "a number > 0 ({}; inf: no saturation)"
    out["limit"] = TwistLimit(
        t.number("max_linear_m_s", limit.max_linear, lambda v: v > 0, rate.format("m/s")),
        t.number("max_angular_rad_s", limit.max_angular, lambda v: v > 0, rate.format("rad/s")),
    )
    return out


def _gain(t: Table):
    """law.gain: λ (1/s) → ConstantGain, or {lambda_0, lambda_inf (1/s), slope} → AdaptiveGain."""
    if not isinstance(t.data["gain"], dict):
        return ConstantGain(t.number("gain", ok=is_positive, expected=_GAIN_EXPECTED))
    g = t.table("gain", ("lambda_0", "lambda_inf", "slope"))
    lam_inf = g.number("lambda_inf", ok=is_positive, expected="a number > 0 (1/s)")
    lam_0 = g.number(
        "lambda_0", ok=lambda v: is_finite(v) and v >= lam_inf, expected="a number ≥ lambda_inf"
    )
    slope = g.number("slope", ok=lambda v: is_finite(v) and v >= 0, expected="a number ≥ 0")
    return AdaptiveGain(lambda_0=lam_0, lambda_inf=lam_inf, slope=slope)


def read_start(top: Table) -> dict:
    """[start] translation_mm (mm), rotation_deg (θu, degrees) → the Scenario's
    ``initial_translation`` (m) and ``initial_rotation`` (rad), the keys given."""
    t = top.table("start", ("translation_mm", "rotation_deg"))
    out = {}
    if t.has("translation_mm"):
        mm = t.bounded("translation_mm", 3, START_BOUND_MM, "mm, the desired optical frame")
        out["initial_translation"] = tuple(v / 1000.0 for v in mm)
    if t.has("rotation_deg"):
        deg = t.bounded("rotation_deg", 3, START_BOUND_DEG, "degrees, θu, desired optical frame")
        out["initial_rotation"] = tuple(math.radians(v) for v in deg)
    return out


def read_sensor(top: Table) -> dict:
    """[sensor] noise_px (px) and [intrinsics] factors (K̂ = K × [fx, fy, cx, cy]) → the
    Scenario's ``noise_px`` and ``intrinsics_factors``, the keys given."""
    sensor = top.table("sensor", ("noise_px",))
    intrinsics = top.table("intrinsics", ("factors",))
    out = {}
    if sensor.has("noise_px"):
        out["noise_px"] = sensor.number(
            "noise_px", ok=lambda v: is_finite(v) and v >= 0, expected="a number ≥ 0 (px)"
        )
    if intrinsics.has("factors"):
        out["intrinsics_factors"] = intrinsics.numbers(
            "factors", 4, ok=is_positive, what="numbers > 0 ([fx, fy, cx, cy])"
        )
    return out


def read_faults(top: Table, world: str) -> dict:
    """[faults] → the Scenario's ``faults``, injected at the sensor and the rig
    (:class:`controllers.sensors.FaultConfig`; rates per frame, outlier_px in px,
    joint_velocity_limit_rad_s in rad/s); absent: none."""
    if not top.has("faults"):
        return {}
    from controllers.sensors import FaultConfig

    t = top.table("faults", _FAULT_KEYS)
    rate = "a number in [0, 1] (per frame)"
    kw = {
        key: t.number(key, ok=lambda v: 0 <= v <= 1, expected=rate)
        for key in ("drop_rate", "occlusion_rate", "outlier_rate")
        if t.has(key)
    }
    if t.has("occlusion_frames"):
        kw["occlusion_frames"] = t.take(
            "occlusion_frames", lambda v: as_integer(v, 1), "an integer ≥ 1 (frames)"
        )
    if t.has("latency_frames"):
        kw["latency_frames"] = t.take("latency_frames", lambda v: as_integer(v, 0, 1), "0 or 1")
    if t.has("outlier_px"):
        kw["outlier_px"] = t.number("outlier_px", ok=is_positive, expected="a number > 0 (px)")
    if t.has("joint_velocity_limit_rad_s"):
        if world != "panda":
            raise t.error("joint_velocity_limit_rad_s", 'world = "panda" (a joint drive)')
        kw["joint_velocity_limit"] = t.number(
            "joint_velocity_limit_rad_s", ok=is_positive, expected="a number > 0 (rad/s)"
        )
    return {"faults": _build(t, lambda: FaultConfig(**kw))}


def read_criteria(t: Table) -> dict:
    """[criteria] (:data:`CRITERIA_KEYS`; lengths in m, angles in degrees, errors in px) → the
    Scenario's ``criteria`` and ``hold_convergence``. The former ``rendered_tolerance`` table is
    refused: the rendered tolerances are measured (:mod:`scenarios.core.noise_floor`)."""
    kw = {}
    for key, (name, convert, ok, expected) in _CRITERIA.items():
        if t.has(key):
            kw[name] = convert(
                t.number(key, ok=lambda v, ok=ok: is_finite(v) and ok(v), expected=expected)
            )
    if t.has("dwell"):
        kw["dwell"] = t.take("dwell", lambda v: as_integer(v, 1), "an integer ≥ 1")
    out = {
        "criteria": OutcomeCriteria(**kw),
        "hold_convergence": t.take("hold_to_end", as_boolean, "true or false", False),
    }
    if t.has("rendered_tolerance"):  # issue 15: measured, no longer hand-set
        raise ConfigurationError(
            f"{t.source}: {t.path('rendered_tolerance')}: no longer read — a rendered run's "
            "tolerances are max([criteria], c × the detection floor measured at the goal) "
            "(scenarios/core/noise_floor.py); remove the table"
        )
    return out


def read_estimation(top: Table) -> dict:
    """[estimation] → the Scenario's ``estimation``, certify-then-servo
    (:class:`controllers.estimation.ExplorationPlan`; max_motion_mm in mm, speed_mm_s in mm/s,
    image_margin_px in px); absent: no estimation."""
    if not top.has("estimation"):
        return {}
    from controllers.estimation import METHODS, ExplorationPlan

    t = top.table("estimation", _ESTIMATION_KEYS)
    d = ExplorationPlan()
    mm = "a number > 0 (mm)"
    plan = dict(
        method=t.choice("method", METHODS, d.method),
        max_motion_m=t.number("max_motion_mm", 1e3 * d.max_motion_m, is_positive, mm) / 1e3,
        speed_m_s=t.number("speed_mm_s", 1e3 * d.speed_m_s, is_positive, "a number > 0 (mm/s)")
        / 1e3,
        check_every=t.take("check_every", lambda v: as_integer(v, 1), "an integer ≥ 1", 5),
        min_views=t.take("min_views", lambda v: as_integer(v, 2), "an integer ≥ 2", 5),
        alpha=t.number("alpha", d.alpha, lambda v: 0 < v < 1, "a number in (0, 1)"),
        image_margin_px=t.number("image_margin_px", d.image_margin_px, is_positive, "a number > 0"),
    )
    return {"estimation": _build(t, lambda: ExplorationPlan(**plan))}
