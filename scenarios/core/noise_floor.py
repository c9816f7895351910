"""The rendered-detection floor, measured at the goal, and the tolerance rule built on it
(issue 15).

With rendered dots the error never reaches the ideal tolerances: the detection's sub-pixel
bias changes with the pose, so a servo with the *exact* depths does not stop at the goal but
wanders around it. :func:`measure_noise_floor` measures that wander on the run's own rig,
target, camera and law:

* the camera starts at the desired pose nudged by :data:`FLOOR_NUDGE_M` (0.5 mm per axis of the
  optical frame: exactly at the goal the detection *is* s*, so nothing would move);
* it servoes with the law and the exact depths ẑ = z (Q = −I) for :data:`FLOOR_STEPS` periods,
  with the plain rendered sensor (no injected pixel noise, no faults: the floor is the
  detection's, the same for a case and its noisier or faulty variants);
* the floor of each error — ‖p − p*‖ of the exact projections (px), the translation (m) and the
  rotation (rad) of the camera pose error — is its **maximum** over the periods after
  :data:`FLOOR_SETTLE` (the nudge has decayed by 0.8³⁰ ≈ 10⁻³ at λΔt = 0.2).

:func:`floored_criteria` is the rule: the tolerances of a rendered run are max(the file's
ideal tolerance, :data:`FLOOR_FACTOR` × the measured floor), the same constant for every file,
and ``noise_floor_px`` is the measured feature floor (the observed-rate window of
:mod:`controllers.outcome` ignores errors below 3× it). Ideal features have no floor (no
measurement, ``noise_floor_px`` = 0). Deterministic (the rendering, the detection and the rig
are), about 180 periods: ~3 s on the Panda.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.camera import Intrinsics
from controllers.depth import ExactDepth
from controllers.errors import ConfigurationError
from controllers.ibvs import LawConfig
from controllers.lie import offset_pose
from controllers.outcome import OutcomeCriteria, OutcomeRule
from controllers.rig import CameraRig

#: c: the tolerances of a rendered run are max(ideal, c × the measured floor)
FLOOR_FACTOR = 2.0
#: periods of the measurement (the first FLOOR_SETTLE are the nudge's transient)
FLOOR_STEPS = 180
FLOOR_SETTLE = 30
#: the nudge off the desired pose (m, optical frame), no rotation
FLOOR_NUDGE_M = (5e-4, -5e-4, 5e-4)
#: the statistic, as the JSON reports it
STATISTIC = "max over the periods after the settle"


@dataclass(frozen=True)
class NoiseFloor:
    """The measured floor: ‖p − p*‖ (px), translation (m) and rotation (rad) of the pose error,
    each the maximum over periods ``settle`` … ``steps`` − 1 of the exact-depth servo at the
    goal; ``factor``: the rule's c."""

    feature_px: float
    translation_m: float
    rotation_rad: float
    steps: int = FLOOR_STEPS
    settle: int = FLOOR_SETTLE
    factor: float = FLOOR_FACTOR

    def to_dict(self) -> dict:
        """As the JSON summary reports it (mm and degrees)."""
        return {
            "feature_px": self.feature_px,
            "translation_mm": 1e3 * self.translation_m,
            "rotation_deg": math.degrees(self.rotation_rad),
            "statistic": STATISTIC,
            "steps": self.steps,
            "settle": self.settle,
            "nudge_mm": [1e3 * v for v in FLOOR_NUDGE_M],
            "factor": self.factor,
        }


def _measuring_rule(steps: int) -> OutcomeRule:
    """A rule that lets the measurement run its ``steps``: nothing converges (tolerances far
    below any floor, held to the end) or stalls; only a real divergence or a lost point ends
    it early (then there is no floor to measure)."""
    c = OutcomeCriteria(
        feature_tol_px=1e-12,
        translation_tol=1e-12,
        rotation_tol=1e-12,
        twist_dead=1e-300,
        divergence_floor_px=1e3,
        max_iterations=steps,
    )
    return OutcomeRule(c, hold_to_end=True)


def measure_noise_floor(
    make_rig: Callable[[], CameraRig],
    sensor,
    law: LawConfig,
    T_world_cam_star: np.ndarray,
    K_hat: Intrinsics | None = None,
    *,
    steps: int = FLOOR_STEPS,
    settle: int = FLOOR_SETTLE,
    nudge_m=FLOOR_NUDGE_M,
) -> NoiseFloor:
    """The floor of the errors at the goal (module docstring): a rig from ``make_rig`` (built
    and closed here), the feature ``sensor`` (the rendered one), the ``law``, the desired pose
    T_world_cam_star (4×4) and K̂; ``steps`` periods, the maximum after ``settle``. A
    ConfigurationError if the exact-depth servo cannot run its steps (then the run itself
    could not be judged against a floor)."""
    from controllers.servo import prepare, servo

    if not (isinstance(steps, int) and isinstance(settle, int) and 0 <= settle < steps):
        raise ConfigurationError(f"noise floor: need 0 ≤ settle < steps, got {settle}, {steps}")
    start = offset_pose(T_world_cam_star, np.asarray(nudge_m, float), np.zeros(3))
    rig = make_rig()
    try:
        setup = prepare(
            rig, sensor, ExactDepth(), law, _measuring_rule(steps), T_world_cam_star, start, K_hat
        )
        res = servo(rig, sensor, setup)
    finally:
        rig.close()
    if res.iterations < steps or res.error is not None:
        raise ConfigurationError(
            "the rendered-detection floor could not be measured: the servo with the exact "
            f"depths from the desired pose ended {res.outcome.value} after {res.iterations} of "
            f"{steps} periods ({res.reason})"
        )
    tr = res.trace
    w = slice(settle, steps)
    return NoiseFloor(
        feature_px=float(np.max(tr.feature_error_px[w])),
        translation_m=float(np.max(np.linalg.norm(tr.translation_error[w], axis=1))),
        rotation_rad=float(np.max(np.linalg.norm(tr.rotation_error[w], axis=1))),
        steps=steps,
        settle=settle,
    )


def floored_criteria(criteria: OutcomeCriteria, floor: NoiseFloor | None) -> OutcomeCriteria:
    """The rule: each convergence tolerance raised to ``floor.factor`` × its measured floor
    (never lowered), ``noise_floor_px`` = the feature floor; ``floor`` None (ideal features):
    the criteria unchanged (``noise_floor_px`` 0). The stall threshold ``twist_dead`` is the
    file's in every mode (with rendered dots the twist jitters far above it wherever the camera
    still moves; raising it with the floor would call a slow approach a stall)."""
    if floor is None:
        return criteria
    c, f = criteria, floor.factor
    return dataclasses.replace(
        c,
        feature_tol_px=max(c.feature_tol_px, f * floor.feature_px),
        translation_tol=max(c.translation_tol, f * floor.translation_m),
        rotation_tol=max(c.rotation_tol, f * floor.rotation_rad),
        noise_floor_px=floor.feature_px,
    )
