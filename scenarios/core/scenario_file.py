"""Scenario files: a :class:`scenarios.core.scenario.Scenario` written as a TOML file.

Read with the standard library's ``tomllib`` and validated key by key before anything is
built: an unknown section or key, a wrong type or an out-of-range value raises
:class:`controllers.errors.ConfigurationError` with one line that starts with the file name and
names the key, the value and what was expected, e.g.
``cases/x.toml: law.gain = -1: expected a number > 0 or a table {lambda_0, lambda_inf, slope}``.

Top level: ``name`` (required; the output file stem), ``description``, ``world`` (``"panda"`` |
``"free_camera"``), ``features`` (``"rendered"`` | ``"ideal"``; the free camera: ideal only),
``steps``, ``control_period_s``, ``expected`` (an outcome value; absent: no claim),
``integrator`` (free camera: ``"exp"`` | ``"first_order"``). Sections (all optional but
``[target]`` and ``[depth]``; an absent key takes the :class:`Scenario` default):

* ``[camera]`` width_px, height_px, fovy_deg (a paper target: the layout's camera by default);
* ``[target]`` kind = ``"paper"`` (case = stable | unstable: the paper's 6 points as posts at the
  case's depths), ``"planar_dots"`` (layout_m [[x, y], …], dot_radius_m, plate_size_m,
  distance_m along the optical axis, the true plane normal n(normal_theta_deg, normal_phi_deg)
  in the desired camera frame, roll_deg) or ``"posts"`` (points_camera_m [[x, y, z], …] in the
  desired optical frame, dot_radius_m, plate_offset_m);
* ``[desired]`` eye_m, pitch_deg of :func:`sim.scene.default_T_world_cam`;
* ``[start]`` translation_mm, rotation_deg (θu): the start offset in the desired optical frame;
* ``[depth]`` model = exact | constant (value_m) | mean | scaled (scale) | planar (theta_deg,
  phi_deg, distance_m) | perturbed (bound and seed, or errors) | explicit (values_m) | paper
  (the paper case's own ẑ);
* ``[law]`` interaction = desired | current | mean, gain = λ (1/s) or {lambda_0, lambda_inf,
  slope}, max_linear_m_s, max_angular_rad_s (``inf``: no saturation);
* ``[sensor]`` noise_px; ``[intrinsics]`` factors = [fx, fy, cx, cy] (K̂ = K × factors);
* ``[faults]`` drop_rate, occlusion_rate, occlusion_frames, latency_frames (0 | 1),
  outlier_rate, outlier_px, joint_velocity_limit_rad_s (Panda only): faults injected at the
  sensor and the rig (:class:`controllers.sensors.FaultConfig`; rates per frame in [0, 1]);
* ``[criteria]`` feature_tol_px, translation_tol_m, rotation_tol_deg, dwell, twist_dead,
  divergence_factor, divergence_floor_px, max_translation_m, min_depth_m, hold_to_end and
  rendered_tolerance = {feature_tol_px, translation_tol_m, rotation_tol_deg, twist_dead}
  (the budget is ``steps``).

``scenarios/cases/example.toml`` is a complete example (shown in the README).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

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
from controllers.outcome import Outcome, OutcomeCriteria
from scenarios.core.paths import CASES_DIR
from scenarios.core.scenario import FEATURES, WORLDS, Scenario

#: The scenario files of the repository (``<name>.toml``).

_REQUIRED = object()
_SECTIONS = (
    "camera",
    "target",
    "desired",
    "start",
    "depth",
    "law",
    "sensor",
    "intrinsics",
    "criteria",
    "estimation",
    "faults",
)
_TOP_KEYS = (
    "name",
    "description",
    "world",
    "features",
    "steps",
    "control_period_s",
    "expected",
    "integrator",
)
_INTEGRATORS = ("exp", "first_order")
_TARGET_KEYS = {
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
_DEPTH_KEYS = {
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
}
_RENDERED_KEYS = ("feature_tol_px", "translation_tol_m", "rotation_tol_deg", "twist_dead")
_GAIN_EXPECTED = "a number > 0 or a table {lambda_0, lambda_inf, slope}"


def case_path(name: str) -> Path:
    """The repository's scenario file ``scenarios/cases/<name>.toml``."""
    return CASES_DIR / f"{name}.toml"


def load_case(name: str) -> Scenario:
    """The scenario of ``scenarios/cases/<name>.toml``."""
    return load_scenario(case_path(name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file (errors: ConfigurationError, one line)."""
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the file: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{source}: not UTF-8 text: {exc.reason}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(f"{source}: TOML syntax error: {msg}") from None
    return scenario_from_dict(data, source)


# --- reading tables --------------------------------------------------------------------------
def _show(value) -> str:
    """A value as the file would write it (one line)."""
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_show(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):  # a TOML basic string: quoted, escapes as JSON's
        return json.dumps(value, ensure_ascii=False, allow_nan=False)
    return str(value)


class _Invalid(Exception):
    """A value is not what the key expects (the message: what was expected)."""


class _Table:
    """One table of the file: rejects unknown keys, reads and checks the known ones."""

    def __init__(self, data: dict, where: str, source: str, keys: Sequence[str] | None) -> None:
        self.data, self.where, self.source = data, where, source
        for key, value in data.items() if keys is not None else ():
            if key not in keys:
                what = "section" if isinstance(value, dict) and not where else "key"
                listed = ", ".join(keys) if keys else "none"
                raise ConfigurationError(
                    f"{source}: {self.path(key)}: unknown {what}; expected one of: {listed}"
                )

    def path(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, expected: str) -> ConfigurationError:
        if key not in self.data:
            return ConfigurationError(
                f"{self.source}: {self.path(key)}: missing; expected {expected}"
            )
        value = _show(self.data[key])
        return ConfigurationError(f"{self.source}: {self.path(key)} = {value}: expected {expected}")

    def has(self, key: str) -> bool:
        return key in self.data

    def take(self, key: str, check: Callable, expected: str, default=_REQUIRED):
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, expected)
            return default
        try:
            return check(self.data[key])
        except _Invalid:
            raise self.error(key, expected) from None

    def number(self, key: str, default=_REQUIRED, ok=lambda v: True, expected="a number"):
        return self.take(key, lambda v: _number(v, ok), expected, default)

    def choice(self, key: str, choices: Sequence[str], default=_REQUIRED) -> str:
        expected = "one of " + ", ".join(f'"{c}"' for c in choices)
        return self.take(key, lambda v: _member(v, choices), expected, default)

    def numbers(self, key: str, size: int, default=_REQUIRED, ok=lambda v: True, what=""):
        expected = f"a list of {size} {what or 'finite numbers'}"
        return self.take(key, lambda v: _vector(v, size, ok), expected, default)

    def table(self, key: str, keys: Sequence[str] | None) -> _Table:
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            raise self.error(key, f"a table [{self.path(key)}]")
        return _Table(value, self.path(key), self.source, keys)


def _number(v, ok=lambda v: True) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or math.isnan(v) or not ok(v):
        raise _Invalid
    return float(v)


def _finite(v) -> bool:
    return math.isfinite(v)


def _positive(v) -> bool:
    return math.isfinite(v) and v > 0


def _integer(v, low: int, high: float = math.inf) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or not low <= v <= high:
        raise _Invalid
    return v


def _member(v, choices: Sequence[str]) -> str:
    if not isinstance(v, str) or v not in choices:
        raise _Invalid
    return v


def _string(v) -> str:
    if not isinstance(v, str):
        raise _Invalid
    return v


def _boolean(v) -> bool:
    if not isinstance(v, bool):
        raise _Invalid
    return v


def _vector(v, size: int | None, ok=_finite) -> tuple[float, ...]:
    if not isinstance(v, list) or (size is not None and len(v) != size) or not v:
        raise _Invalid
    return tuple(_number(x, lambda x: _finite(x) and ok(x)) for x in v)


def _rows(v, cols: int, ok=_finite) -> np.ndarray:
    if not isinstance(v, list) or len(v) < 3:
        raise _Invalid
    return np.array([_vector(row, cols, ok) for row in v])


# --- the sections ----------------------------------------------------------------------------
def scenario_from_dict(data: dict, source: str) -> Scenario:
    """Validate the parsed file ``data`` (``source``: its name in the messages) → Scenario."""
    top = _Table(data, "", source, (*_TOP_KEYS, *_SECTIONS))
    fields = _header(top)
    T_world_cam_star = _desired(top.table("desired", ("eye_m", "pitch_deg")))
    target_t = _kinded(top, "target", "kind", _TARGET_KEYS)
    target, T_cam_target, paper = _target(target_t, target_t.data["kind"])
    depth_t = _kinded(top, "depth", "model", _DEPTH_KEYS)
    criteria_t = top.table("criteria", (*_CRITERIA, "dwell", "hold_to_end", "rendered_tolerance"))
    fields.update(
        target=target,
        T_world_target=T_world_cam_star @ T_cam_target,
        T_world_cam_star=T_world_cam_star,
        depth=_depth(depth_t, depth_t.data["model"], target.n_points, paper),
        camera=_camera(top.table("camera", ("width_px", "height_px", "fovy_deg")), paper),
        **_law(top.table("law", ("interaction", "gain", "max_linear_m_s", "max_angular_rad_s"))),
        **_start(top.table("start", ("translation_mm", "rotation_deg"))),
        **_sensor(top),
        **_criteria(criteria_t),
        **_estimation(top),
        **_faults(top, fields.get("world", _default("world"))),
    )
    try:
        scn = Scenario(**fields)
    except IBVSError as exc:
        raise ConfigurationError(f"{source}: {exc}") from None
    _check_at_goal(scn, source)
    return scn


def _default(name: str):
    """The :class:`Scenario` default of field ``name``."""
    f = Scenario.__dataclass_fields__[name]
    return f.default_factory() if callable(f.default_factory) else f.default


def _kinded(top: _Table, section: str, key: str, kinds: dict) -> _Table:
    """A section whose keys depend on its ``key`` (target kind, depth model)."""
    kind = top.table(section, None).choice(key, tuple(kinds))
    return top.table(section, (key, *kinds[kind]))


def _build(t: _Table, make: Callable):
    try:
        return make()
    except IBVSError as exc:
        raise ConfigurationError(f"{t.source}: [{t.where}]: {exc}") from None


def _name(v) -> str:
    if not isinstance(v, str) or not v or not all(c.isalnum() or c in "_-." for c in v):
        raise _Invalid
    return v


def _header(top: _Table) -> dict:
    world = top.choice("world", WORLDS, "panda")
    features = top.choice("features", FEATURES, "ideal" if world == "free_camera" else "rendered")
    if world == "free_camera" and features != "ideal":
        raise top.error("features", '"ideal" (the free camera has ideal features only)')
    out = {
        "name": top.take("name", _name, "a non-empty file-name stem (letters, digits, _ - .)"),
        "description": top.take("description", _string, "a string", ""),
        "world": world,
        "features": features,
    }
    if top.has("steps"):
        out["steps"] = top.take("steps", lambda v: _integer(v, 1), "an integer ≥ 1")
    if top.has("control_period_s"):
        out["control_period"] = top.number(
            "control_period_s", ok=_positive, expected="a number > 0"
        )
    if top.has("integrator"):
        if world != "free_camera":
            raise top.error("integrator", 'no integrator: it is a key of world = "free_camera"')
        out["integrator"] = top.choice("integrator", _INTEGRATORS)
    if top.has("expected"):
        out["expected"] = Outcome(top.choice("expected", tuple(o.value for o in Outcome)))
    return out


def _desired(t: _Table) -> np.ndarray:
    from sim.scene import DEFAULT_CAMERA_EYE, DEFAULT_CAMERA_PITCH_DEG, default_T_world_cam

    eye = t.numbers("eye_m", 3, tuple(float(v) for v in DEFAULT_CAMERA_EYE))
    pitch = t.number("pitch_deg", DEFAULT_CAMERA_PITCH_DEG, _finite, "a finite number (degrees)")
    return default_T_world_cam(np.array(eye), pitch)


def planar_pose(distance: float, theta: float = 0.0, phi: float = 0.0, roll: float = 0.0):
    """T_cam_target of a planar target whose centre is ``distance`` m along the optical axis and
    whose plane normal in the camera frame is n(θ, φ) = (cos θ sin φ, sin θ sin φ, cos φ)
    (section IV-A); ``roll`` turns the camera about its optical axis as in
    :func:`sim.targets.T_target_cam_facing` (θ = φ = 0: the inverse of that pose)."""

    def rz(a: float) -> np.ndarray:
        c, s = math.cos(a), math.sin(a)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    c, s = math.cos(phi), math.sin(phi)
    ry = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    R = rz(theta) @ ry @ rz(-roll) @ np.diag([1.0, -1.0, -1.0])
    return make_transform(R, [0.0, 0.0, distance])


def _target(t: _Table, kind: str):
    """(target, its pose in the desired optical frame, (layout, case) of a paper target)."""
    from sim.targets import Target, planar_dot_target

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
            lambda v: _rows(v, 3),
            "a list of ≥ 3 points [x, y, z] (m, desired optical frame) with z > 0",
        )
        if np.any(P[:, 2] <= 0):
            raise t.error("points_camera_m", "points in front of the camera (every z > 0)")
        radius = t.number("dot_radius_m", 0.012, _positive, radius_expected)
        offset = t.number("plate_offset_m", 0.03, _positive, radius_expected)
        target = _build(t, lambda: Target.from_camera_points(P, radius=radius, plate_offset=offset))
        return target, invert(target.T_target_cam_reference), None
    layout = t.take("layout_m", lambda v: _rows(v, 2), "a list of ≥ 3 points [x, y] (m)", None)
    radius = t.number("dot_radius_m", 0.015, _positive, radius_expected)
    plate = t.numbers("plate_size_m", 2, (0.32, 0.32), _positive, "numbers > 0 (m)")
    distance = t.number("distance_m", ok=_positive, expected="a number > 0 (m)")
    theta, phi, roll = (
        math.radians(t.number(k, 0.0, _finite, "a finite number (degrees)"))
        for k in ("normal_theta_deg", "normal_phi_deg", "roll_deg")
    )
    target = _build(t, lambda: planar_dot_target(layout, radius=radius, plate_size=plate))
    return target, planar_pose(distance, theta, phi, roll), None


def _camera(t: _Table, paper):
    from sim.scene import CameraConfig

    if paper is not None:
        w, h, fovy = paper[0].image
        default = CameraConfig(width=int(w), height=int(h), fovy_deg=float(fovy))
    else:
        default = _default("camera")
    size, px = "an integer in [16, 4096]", lambda v: _integer(v, 16, 4096)
    return CameraConfig(
        width=t.take("width_px", px, size, default.width),
        height=t.take("height_px", px, size, default.height),
        fovy_deg=t.number(
            "fovy_deg", default.fovy_deg, lambda v: 1 < v < 150, "a number in (1, 150)"
        ),
    )


def _depth(t: _Table, model: str, n: int, paper):
    """The assumed depth model ẑ of [depth] (n: the target's number of points)."""
    meters = "a number > 0 (m)"
    degrees = "a finite number (degrees)"
    if model == "exact":
        return ExactDepth()
    if model == "mean":
        return MeanDepth()
    if model == "constant":
        return ConstantDepth(t.number("value_m", ok=_positive, expected=meters))
    if model == "scaled":
        return ScaledDepth(t.number("scale", ok=_positive, expected="a number > 0"))
    if model == "planar":
        return PlanarDepth(
            math.radians(t.number("theta_deg", ok=_finite, expected=degrees)),
            math.radians(t.number("phi_deg", ok=_finite, expected=degrees)),
            t.number("distance_m", 1.0, _positive, meters),
        )
    if model == "explicit":
        expected = f"a list of {n} numbers > 0 (m), one per target point"
        return ExplicitDepth(t.take("values_m", lambda v: _vector(v, n, _positive), expected))
    if model == "perturbed":
        return _perturbed(t, n)
    if paper is None:
        raise t.error("model", 'a [target] of kind "paper" for the model "paper"')
    layout, case = paper
    z_hat = layout.case(case).z_hat
    if np.all(z_hat == z_hat[0]):
        return ConstantDepth(float(z_hat[0]))
    return ExplicitDepth(tuple(float(z) for z in z_hat))


def _perturbed(t: _Table, n: int) -> PerturbedDepth:
    """ẑ_i = (1 + ε_i) z_i: ε given (``errors``) or drawn (``bound``, ``seed``)."""
    if t.has("errors"):
        for key in ("bound", "seed"):
            if t.has(key):
                raise t.error(key, "no bound or seed with errors = [...] (give one or the other)")
        expected = f"a list of {n} numbers > -1, one per target point"
        return PerturbedDepth(t.take("errors", lambda v: _vector(v, n, lambda e: e > -1), expected))
    bound = t.number("bound", ok=lambda v: 0 <= v < 1, expected="a number in [0, 1) (or errors)")
    seed = t.take("seed", lambda v: _integer(v, 0), "an integer ≥ 0", 0)
    return PerturbedDepth.draw(n, bound, seed)


def _law(t: _Table) -> dict:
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


def _gain(t: _Table):
    if not isinstance(t.data["gain"], dict):
        return ConstantGain(t.number("gain", ok=_positive, expected=_GAIN_EXPECTED))
    g = t.table("gain", ("lambda_0", "lambda_inf", "slope"))
    lam_inf = g.number("lambda_inf", ok=_positive, expected="a number > 0 (1/s)")
    lam_0 = g.number(
        "lambda_0", ok=lambda v: _finite(v) and v >= lam_inf, expected="a number ≥ lambda_inf"
    )
    slope = g.number("slope", ok=lambda v: _finite(v) and v >= 0, expected="a number ≥ 0")
    return AdaptiveGain(lambda_0=lam_0, lambda_inf=lam_inf, slope=slope)


def _start(t: _Table) -> dict:
    out = {}
    if t.has("translation_mm"):
        out["initial_translation"] = tuple(v / 1000.0 for v in t.numbers("translation_mm", 3))
    if t.has("rotation_deg"):
        out["initial_rotation"] = tuple(math.radians(v) for v in t.numbers("rotation_deg", 3))
    return out


def _sensor(top: _Table) -> dict:
    sensor = top.table("sensor", ("noise_px",))
    intrinsics = top.table("intrinsics", ("factors",))
    out = {}
    if sensor.has("noise_px"):
        out["noise_px"] = sensor.number(
            "noise_px", ok=lambda v: _finite(v) and v >= 0, expected="a number ≥ 0 (px)"
        )
    if intrinsics.has("factors"):
        out["intrinsics_factors"] = intrinsics.numbers(
            "factors", 4, ok=_positive, what="numbers > 0 ([fx, fy, cx, cy])"
        )
    return out


_FAULT_KEYS = (
    "drop_rate",
    "occlusion_rate",
    "occlusion_frames",
    "latency_frames",
    "outlier_rate",
    "outlier_px",
    "joint_velocity_limit_rad_s",
)


def _faults(top: _Table, world: str) -> dict:
    """[faults]: faults injected at the sensor and the rig (controllers.sensors.FaultConfig)."""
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
            "occlusion_frames", lambda v: _integer(v, 1), "an integer ≥ 1 (frames)"
        )
    if t.has("latency_frames"):
        kw["latency_frames"] = t.take("latency_frames", lambda v: _integer(v, 0, 1), "0 or 1")
    if t.has("outlier_px"):
        kw["outlier_px"] = t.number("outlier_px", ok=_positive, expected="a number > 0 (px)")
    if t.has("joint_velocity_limit_rad_s"):
        if world != "panda":
            raise t.error("joint_velocity_limit_rad_s", 'world = "panda" (a joint drive)')
        kw["joint_velocity_limit"] = t.number(
            "joint_velocity_limit_rad_s", ok=_positive, expected="a number > 0 (rad/s)"
        )
    return {"faults": _build(t, lambda: FaultConfig(**kw))}


def _criteria(t: _Table) -> dict:
    kw = {}
    for key, (name, convert, ok, expected) in _CRITERIA.items():
        if t.has(key):
            kw[name] = convert(
                t.number(key, ok=lambda v, ok=ok: _finite(v) and ok(v), expected=expected)
            )
    if t.has("dwell"):
        kw["dwell"] = t.take("dwell", lambda v: _integer(v, 1), "an integer ≥ 1")
    out = {
        "criteria": OutcomeCriteria(**kw),
        "hold_convergence": t.take("hold_to_end", _boolean, "true or false", False),
    }
    if t.has("rendered_tolerance"):
        r = t.table("rendered_tolerance", tuple(_RENDERED_KEYS))
        values = list(_default("rendered_tolerance"))
        for i, key in enumerate(_RENDERED_KEYS):
            _, convert, ok, expected = _CRITERIA[key]
            if r.has(key):
                values[i] = convert(
                    r.number(key, ok=lambda v, ok=ok: _finite(v) and ok(v), expected=expected)
                )
        out["rendered_tolerance"] = tuple(values)
    return out


_ESTIMATION_KEYS = (
    "method",
    "max_motion_mm",
    "speed_mm_s",
    "check_every",
    "min_views",
    "alpha",
    "image_margin_px",
)


def _estimation(top: _Table) -> dict:
    """[estimation]: certify-then-servo (scenarios/certify.py); absent: no estimation."""
    if not top.has("estimation"):
        return {}
    from controllers.estimation import METHODS, ExplorationPlan

    t = top.table("estimation", _ESTIMATION_KEYS)
    d = ExplorationPlan()
    mm = "a number > 0 (mm)"
    plan = dict(
        method=t.choice("method", METHODS, d.method),
        max_motion_m=t.number("max_motion_mm", 1e3 * d.max_motion_m, _positive, mm) / 1e3,
        speed_m_s=t.number("speed_mm_s", 1e3 * d.speed_m_s, _positive, "a number > 0 (mm/s)") / 1e3,
        check_every=t.take("check_every", lambda v: _integer(v, 1), "an integer ≥ 1", 5),
        min_views=t.take("min_views", lambda v: _integer(v, 2), "an integer ≥ 2", 5),
        alpha=t.number("alpha", d.alpha, lambda v: 0 < v < 1, "a number in (0, 1)"),
        image_margin_px=t.number("image_margin_px", d.image_margin_px, _positive, "a number > 0"),
    )
    return {"estimation": _build(t, lambda: ExplorationPlan(**plan))}


def _check_at_goal(scn: Scenario, source: str) -> None:
    """At the desired pose every target point is in front of the camera and the depth model
    gives ẑ* (a clear error now, not at the first step of a run)."""
    from controllers.depth import as_depth_source

    X = scn.target.points_in(invert(scn.T_world_cam_star) @ scn.T_world_target)
    if np.any(X[:, 2] <= 0):
        raise ConfigurationError(
            f"{source}: [target]: points behind the desired camera (Z = {np.round(X[:, 2], 3)})"
        )
    try:
        as_depth_source(scn.depth).initial(X[:, :2] / X[:, 2:], X[:, 2])
    except IBVSError as exc:
        raise ConfigurationError(f"{source}: [depth]: {exc}") from None
