"""Scenario files: a :class:`scenarios.core.scenario.Scenario` written as a TOML file.

Read with the standard library's ``tomllib`` (a regular file of at most 1 MiB,
:data:`MAX_FILE_BYTES`, checked before it is read) and validated key by key before anything is
built: an unknown section or key, a wrong type or an out-of-range value raises
:class:`controllers.errors.ConfigurationError` with one line that starts with the file name and
names the key, the value and what was expected, e.g.
``cases/x.toml: law.gain = -1: expected a number > 0 or a table {lambda_0, lambda_inf, slope}``.

Top level: ``name`` (required; the output file stem, ≤ 100 characters), ``description``,
``world`` (``"panda"`` | ``"free_camera"``), ``features`` (``"rendered"`` | ``"ideal"``; the
free camera: ideal only), ``steps``, ``control_period_s`` (in [0.001, 1] s), ``expected`` (an
outcome value; absent: no claim), ``integrator`` (free camera: ``"exp"`` | ``"first_order"``).
Sections (all optional but ``[target]`` and ``[depth]``; an absent key takes the
:class:`Scenario` default):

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
  divergence_factor, divergence_floor_px, max_translation_m, min_depth_m, decide_factor and
  hold_to_end (the budget is ``steps``; with rendered features the tolerances follow the floor
  measured at the goal, :mod:`scenarios.core.noise_floor`);
* ``[estimation]`` method, max_motion_mm, speed_mm_s, check_every, min_views, alpha,
  image_margin_px: certify-then-servo (:class:`controllers.estimation.ExplorationPlan`; absent:
  no estimation).

``scenarios/cases/example.toml`` is a complete example (shown in the README). Here: the loader
and the strict table reader; the section readers are in :mod:`scenarios.core.file_sections`, the
typed value checks in :mod:`scenarios.core.file_values`.
"""

from __future__ import annotations

import json
import math
import os
import stat
import tomllib
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError, IBVSError
from controllers.lie import invert
from controllers.outcome import Outcome
from scenarios.core.file_sections import (
    CRITERIA_KEYS,
    DEPTH_KEYS,
    TARGET_KEYS,
    planar_pose,
    read_camera,
    read_criteria,
    read_depth,
    read_desired,
    read_estimation,
    read_faults,
    read_law,
    read_sensor,
    read_start,
    read_target,
)
from scenarios.core.file_values import (
    InvalidValue,
    as_choice,
    as_integer,
    as_number,
    as_stem,
    as_string,
    as_vector,
)
from scenarios.core.paths import CASES_DIR
from scenarios.core.scenario import FEATURES, WORLDS, Scenario

__all__ = [
    "CASES_DIR",
    "MAX_FILE_BYTES",
    "MAX_NAME_LENGTH",
    "Table",
    "case_path",
    "load_case",
    "load_scenario",
    "planar_pose",
    "scenario_from_dict",
    "show_toml_value",
]

#: The largest scenario file read (bytes, 1 MiB; the committed ones are under 3 KB). A larger
#: file, or one that is not a regular file (a FIFO, a device, a directory), is refused before
#: a byte of it is read.
MAX_FILE_BYTES = 1 << 20
#: The longest scenario name (characters): it names the output files and their lock.
MAX_NAME_LENGTH = 100
#: The longest value shown in a message (characters; a longer one is cut with "…").
_SHOWN = 120
_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)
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


def case_path(name: str) -> Path:
    """The repository's scenario file ``scenarios/cases/<name>.toml``."""
    return CASES_DIR / f"{name}.toml"


def load_case(name: str) -> Scenario:
    """The scenario of ``scenarios/cases/<name>.toml``."""
    return load_scenario(case_path(name))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate one scenario file (errors: ConfigurationError, one line): a regular
    file of at most :data:`MAX_FILE_BYTES`, UTF-8, TOML."""
    source = str(path)
    try:
        text = _read_bytes(path, source).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigurationError(f"{source}: not UTF-8 text: {exc.reason}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = " ".join(str(exc).split())
        raise ConfigurationError(f"{source}: TOML syntax error: {msg}") from None
    except RecursionError:
        raise ConfigurationError(
            f"{source}: TOML nested too deeply (arrays or inline tables within each other)"
        ) from None
    try:
        return scenario_from_dict(data, source)
    except RecursionError:  # a value nested deeply enough to exhaust the validation's stack
        raise ConfigurationError(f"{source}: TOML nested too deeply") from None


def _read_bytes(path: str | Path, source: str) -> bytes:
    """The bytes of a regular file of at most MAX_FILE_BYTES. Opened without blocking (a FIFO
    with no writer would block ``open``) and checked with ``fstat`` on the open file (no race
    between the check and the read); at most MAX_FILE_BYTES + 1 bytes are ever read."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except (OSError, ValueError) as exc:  # ValueError: a NUL byte in the path
        why = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise ConfigurationError(f"{source}: cannot read the file: {why}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = next((name for test, name in _KINDS if test(st.st_mode)), "a special file")
            raise ConfigurationError(f"{source}: not a regular file ({kind})")
        if st.st_size > MAX_FILE_BYTES:
            raise _too_large(source, st.st_size)
        chunks, size = [], 0
        while size <= MAX_FILE_BYTES and (chunk := os.read(fd, MAX_FILE_BYTES + 1 - size)):
            chunks.append(chunk)
            size += len(chunk)
    except OSError as exc:
        raise ConfigurationError(f"{source}: cannot read the file: {exc.strerror}") from None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) > MAX_FILE_BYTES:  # it grew after fstat
        raise _too_large(source, len(data))
    return data


def _too_large(source: str, size: int) -> ConfigurationError:
    return ConfigurationError(
        f"{source}: {size} bytes: a scenario file is at most {MAX_FILE_BYTES} bytes (1 MiB)"
    )


# --- reading tables --------------------------------------------------------------------------
def show_toml_value(value) -> str:
    """``value`` (as ``tomllib`` parsed it) written as a TOML file would write it, on one line:
    strings quoted, booleans ``true``/``false``, ``inf``/``nan``, inline tables and arrays."""
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {show_toml_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(show_toml_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):  # a TOML basic string: quoted, escapes as JSON's
        return json.dumps(value, ensure_ascii=False, allow_nan=False)
    return str(value)


class Table:
    """One table of the file (``where``: its dotted path, "" at the top; ``source``: the file's
    name in the messages): rejects unknown keys (``keys``; None: accept any), reads and checks
    the known ones. Every error is a one-line ConfigurationError naming the file, the key, the
    value and what was expected."""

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
        """The dotted path of ``key`` in the file (``law.gain``)."""
        return f"{self.where}.{key}" if self.where else key

    def error(self, key: str, expected: str) -> ConfigurationError:
        """The error for ``key``: missing, or its value is not ``expected``."""
        if key not in self.data:
            return ConfigurationError(
                f"{self.source}: {self.path(key)}: missing; expected {expected}"
            )
        value = show_toml_value(self.data[key])
        if len(value) > _SHOWN:
            value = value[: _SHOWN - 1] + "…"
        return ConfigurationError(f"{self.source}: {self.path(key)} = {value}: expected {expected}")

    def has(self, key: str) -> bool:
        """Whether the file gives ``key``."""
        return key in self.data

    def take(self, key: str, check: Callable, expected: str, default=_REQUIRED):
        """``check(value)`` of ``key`` (a check of :mod:`scenarios.core.file_values`), or
        ``default`` if absent (no default: required)."""
        if key not in self.data:
            if default is _REQUIRED:
                raise self.error(key, expected)
            return default
        try:
            return check(self.data[key])
        except InvalidValue:
            raise self.error(key, expected) from None

    def number(self, key: str, default=_REQUIRED, ok=lambda v: True, expected="a number"):
        """``key`` as a float for which ``ok`` holds."""
        return self.take(key, lambda v: as_number(v, ok), expected, default)

    def choice(self, key: str, choices: Sequence[str], default=_REQUIRED) -> str:
        """``key`` as one of the strings ``choices``."""
        expected = "one of " + ", ".join(f'"{c}"' for c in choices)
        return self.take(key, lambda v: as_choice(v, choices), expected, default)

    def numbers(self, key: str, size: int, default=_REQUIRED, ok=lambda v: True, what=""):
        """``key`` as a tuple of ``size`` finite floats for which ``ok`` holds (``what``: how
        the message names them)."""
        expected = f"a list of {size} {what or 'finite numbers'}"
        return self.take(key, lambda v: as_vector(v, size, ok), expected, default)

    def bounded(self, key: str, size: int, bound: float, unit: str, default=_REQUIRED):
        """``key`` as a tuple of ``size`` numbers, each in [−``bound``, ``bound``] (``unit``:
        how the message names their unit and frame)."""
        what = f"numbers in [{-bound:g}, {bound:g}] ({unit})"
        return self.numbers(key, size, default, lambda v: -bound <= v <= bound, what)

    def table(self, key: str, keys: Sequence[str] | None) -> Table:
        """The sub-table ``key`` (absent: empty) with its ``keys`` (None: accept any)."""
        value = self.data.get(key, {})
        if not isinstance(value, dict):
            raise self.error(key, f"a table [{self.path(key)}]")
        return Table(value, self.path(key), self.source, keys)


# --- the file --------------------------------------------------------------------------------
def scenario_from_dict(data: dict, source: str) -> Scenario:
    """Validate the parsed file ``data`` (``source``: its name in the messages) → Scenario."""
    try:
        return _scenario(data, source)
    except ConfigurationError:
        raise
    except IBVSError as exc:  # a model's own refusal, e.g. a constant depth of 1e300 m
        raise ConfigurationError(f"{source}: {exc}") from None


def _scenario(data: dict, source: str) -> Scenario:
    top = Table(data, "", source, (*_TOP_KEYS, *_SECTIONS))
    fields = _header(top)
    T_world_cam_star = read_desired(top)
    target_t = _kinded(top, "target", "kind", TARGET_KEYS)
    target, T_cam_target, paper = read_target(target_t)
    depth_t = _kinded(top, "depth", "model", DEPTH_KEYS)
    criteria_t = top.table("criteria", CRITERIA_KEYS)
    fields.update(
        target=target,
        T_world_target=T_world_cam_star @ T_cam_target,
        T_world_cam_star=T_world_cam_star,
        depth=read_depth(depth_t, target.n_points, paper),
        camera=read_camera(top, paper),
        **read_law(top),
        **read_start(top),
        **read_sensor(top),
        **read_criteria(criteria_t),
        **read_estimation(top),
        **read_faults(top, fields["world"]),
    )
    try:
        scn = Scenario(**fields)
    except IBVSError as exc:
        raise ConfigurationError(f"{source}: {exc}") from None
    _check_at_goal(scn, source)
    return scn


def _kinded(top: Table, section: str, key: str, kinds: dict) -> Table:
    """A section whose keys depend on its ``key`` (target kind, depth model)."""
    kind = top.table(section, None).choice(key, tuple(kinds))
    return top.table(section, (key, *kinds[kind]))


def _header(top: Table) -> dict:
    """The top-level keys → the Scenario's name, description, world, features and, the keys
    given, steps, control_period (s), integrator and expected."""
    world = top.choice("world", WORLDS, "panda")
    features = top.choice("features", FEATURES, "ideal" if world == "free_camera" else "rendered")
    if world == "free_camera" and features != "ideal":
        raise top.error("features", '"ideal" (the free camera has ideal features only)')
    stem = f"a non-empty file-name stem of at most {MAX_NAME_LENGTH} characters"
    out = {
        "name": top.take(
            "name", lambda v: as_stem(v, MAX_NAME_LENGTH), f"{stem} (letters, digits, _ - .)"
        ),
        "description": top.take("description", as_string, "a string", ""),
        "world": world,
        "features": features,
    }
    if top.has("steps"):
        out["steps"] = top.take("steps", lambda v: as_integer(v, 1), "an integer ≥ 1")
    if top.has("control_period_s"):  # a servo loop's: from 1 kHz to 1 Hz
        out["control_period"] = top.number(
            "control_period_s", ok=lambda v: 1e-3 <= v <= 1, expected="a number in [0.001, 1] (s)"
        )
    if top.has("integrator"):
        if world != "free_camera":
            raise top.error("integrator", 'no integrator: it is a key of world = "free_camera"')
        out["integrator"] = top.choice("integrator", _INTEGRATORS)
    if top.has("expected"):
        out["expected"] = Outcome(top.choice("expected", tuple(o.value for o in Outcome)))
    return out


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
