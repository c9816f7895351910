"""A scenario: everything that defines one servo experiment, as data.

Written by hand in Python, or read from a TOML file (:mod:`scenarios.core.scenario_file`); run by
:func:`scenarios.core.runner.run` (through :func:`scenarios.core.plan.make_plan`) on either
world:

* ``world = "panda"``: the MuJoCo Panda with its wrist camera (:class:`sim.panda_rig.PandaRig`),
  rendered dots through OpenCV (``features = "rendered"``) or the exact projection
  (``"ideal"``);
* ``world = "free_camera"``: the paper's free-flying camera (:class:`sim.free_camera.FreeCamera`),
  ideal features only.

Poses: ``T_world_target`` places the target, ``T_world_cam_star`` is the desired optical camera
pose; the camera starts at ``T_world_cam_star · [exp([θu]×), t]`` with t = ``initial_translation``
(m) and θu = ``initial_rotation`` (rad), both in the desired optical frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from controllers.arrays import readonly
from controllers.depth import as_depth_source
from controllers.errors import ConfigurationError, InvalidInputError
from controllers.estimation import ExplorationPlan
from controllers.ibvs import ConstantGain, Gain, InteractionChoice, LawConfig, TwistLimit, as_gain
from controllers.interaction import as_integer, as_real, as_real_number, check_scale
from controllers.kinematics import DLSConfig
from controllers.lie import as_transform
from controllers.outcome import Outcome, OutcomeCriteria, OutcomeRule
from controllers.sensors import FaultConfig, check_noise
from sim.free_camera import INTEGRATORS
from sim.scene import CameraConfig
from sim.targets import Target

WORLDS = ("panda", "free_camera")
FEATURES = ("rendered", "ideal")


def _configured(convert, *args):
    """A house converter's answer; its refusal as the ConfigurationError of a scenario field."""
    try:
        return convert(*args)
    except InvalidInputError as exc:
        raise ConfigurationError(str(exc)) from None


@dataclass(frozen=True, eq=False)
class Scenario:
    """One experiment (see the module docstring).

    depth: the assumed depth model ẑ (a DepthDistribution, a DepthSource or a plain callable
    f(s, z) → ẑ); choice / gain / limit: the IBVS law; intrinsics_factors: K̂ = K with
    (fx, fy, cx, cy) multiplied by these; noise_px: Gaussian pixel noise σ on the measured
    points (seeded); criteria: the outcome monitor (its budget is ``steps``); hold_convergence:
    convergence counts only if it still holds at the last step (with rendered features the
    tolerances are raised to the detection floor measured when the run is planned:
    :mod:`scenarios.core.noise_floor`); expected: the outcome the scenario is meant to show
    (None: no claim); integrator: of the free camera.
    """

    name: str
    description: str
    target: Target
    T_world_target: np.ndarray
    T_world_cam_star: np.ndarray
    depth: object
    world: str = "panda"
    #: "rendered" (the Panda's wrist image + OpenCV) or "ideal"; None: rendered on the Panda,
    #: ideal on the free camera (which has no image)
    features: str | None = None
    choice: InteractionChoice = InteractionChoice.DESIRED
    gain: Gain = field(default_factory=lambda: ConstantGain(5.0))
    limit: TwistLimit = field(default_factory=lambda: TwistLimit(0.25, 0.6))
    #: the paper's start (§IV-C; signs as read from the extracted text)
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
    hold_convergence: bool = False
    integrator: str = "exp"
    #: certify-then-servo (controllers.estimation.ExplorationPlan): explore, estimate and
    #: certify ẑ first, then servo (None: servo straight away)
    estimation: object = None
    #: faults injected at the sensor and the rig (controllers.sensors.FaultConfig; None: none)
    faults: object = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not isinstance(self.description, str):
            raise ConfigurationError(
                f"name and description must be text, got {self.name!r}, {self.description!r}"
            )
        if not self.name or not all(c.isalnum() or c in "_-." for c in self.name):
            raise ConfigurationError(
                f"scenario name must be a non-empty file-name stem (letters, digits, _ - .), "
                f"got {self.name!r}"
            )
        if self.world not in WORLDS:
            raise ConfigurationError(f"world must be one of {WORLDS}, got {self.world!r}")
        if self.features is None:
            object.__setattr__(self, "features", "rendered" if self.world == "panda" else "ideal")
        if self.features not in FEATURES:
            raise ConfigurationError(f"features must be one of {FEATURES}, got {self.features!r}")
        if not isinstance(self.target, Target):
            raise ConfigurationError(f"target must be a sim.targets.Target, got {self.target!r}")
        for key in ("T_world_target", "T_world_cam_star"):
            object.__setattr__(self, key, readonly(as_transform(getattr(self, key), key)))
        as_depth_source(self.depth)  # a clear error now, not deep inside the run
        law = LawConfig(self.choice, self.gain, self.limit)
        object.__setattr__(self, "choice", law.choice)
        object.__setattr__(self, "gain", as_gain(self.gain))
        for key, size in (
            ("initial_translation", 3),
            ("initial_rotation", 3),
            ("intrinsics_factors", 4),
        ):
            vals = _configured(as_real, getattr(self, key), key)
            if vals.shape != (size,) or not np.all(np.isfinite(vals)):
                raise ConfigurationError(f"{key} must be {size} finite numbers, got {vals}")
            object.__setattr__(self, key, tuple(vals.tolist()))
        if not all(f > 0 for f in self.intrinsics_factors):
            raise ConfigurationError(
                f"intrinsics_factors must be > 0, got {self.intrinsics_factors}"
            )
        check_scale(self.intrinsics_factors, "an intrinsics factor")
        object.__setattr__(self, "noise_px", check_noise(self.noise_px))
        period = _configured(as_real_number, self.control_period, "control_period")
        if not (math.isfinite(period) and period > 0):
            raise ConfigurationError(f"control_period must be > 0 s, got {self.control_period}")
        object.__setattr__(self, "control_period", period)
        object.__setattr__(self, "steps", _configured(as_integer, self.steps, "steps", 1))
        if self.expected is not None and not isinstance(self.expected, Outcome):
            raise ConfigurationError(f"expected must be an Outcome or None, got {self.expected!r}")
        self._check_parts()

    def _check_parts(self) -> None:
        """The fields that are objects of their own: of their type, refused now rather than
        failing inside the run."""
        for key, kind in (
            ("camera", CameraConfig),
            ("criteria", OutcomeCriteria),
            ("dls", DLSConfig),
        ):
            if not isinstance(getattr(self, key), kind):
                raise ConfigurationError(
                    f"{key} must be a {kind.__name__}, got {getattr(self, key)!r}"
                )
        for key, kind in (("estimation", ExplorationPlan), ("faults", FaultConfig)):
            value = getattr(self, key)
            if value is not None and not isinstance(value, kind):
                raise ConfigurationError(f"{key} must be a {kind.__name__} or None, got {value!r}")
        for key in ("hold_convergence",):
            if not isinstance(getattr(self, key), bool | np.bool_):
                raise ConfigurationError(f"{key} must be True or False, got {getattr(self, key)!r}")
        if not isinstance(self.integrator, str) or self.integrator not in INTEGRATORS:
            raise ConfigurationError(
                f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}"
            )

    @classmethod
    def from_points(cls, name: str, points_camera, depth, **fields) -> Scenario:
        """A scenario on your own target: ``points_camera`` (n, 3) in metres in the desired
        optical frame (drawn as dots on posts for the Panda), the desired camera at the scene's
        default pose, ``depth`` any depth model (a plain callable f(s, z) → ẑ will do); every
        other field by keyword (``world="free_camera"``, ``choice="current"``, ...)."""
        from controllers.lie import invert
        from sim.scene import default_T_world_cam

        target = Target.from_camera_points(as_real(points_camera, "points_camera"), name=name)
        T_world_cam_star = default_T_world_cam()
        return cls(
            name=name,
            description=fields.pop("description", f"{name}: {target.n_points} points"),
            target=target,
            T_world_target=T_world_cam_star @ invert(target.T_target_cam_reference),
            T_world_cam_star=T_world_cam_star,
            depth=depth,
            **fields,
        )

    @property
    def law(self) -> LawConfig:
        return LawConfig(self.choice, self.gain, self.limit)

    def rule(self, steps: int, rendered: bool = False, floor=None) -> OutcomeRule:
        """The outcome rule of a run of ``steps``. ``floor``: the rendered-detection floor
        measured at the goal (:class:`scenarios.core.noise_floor.NoiseFloor`), which raises the
        tolerances to c × its values (:func:`scenarios.core.noise_floor.floored_criteria`); a
        rendered run needs it (the plan measures it), ideal features have none."""
        from dataclasses import replace

        from scenarios.core.noise_floor import floored_criteria

        if rendered and floor is None:
            raise ConfigurationError(
                f"{self.name}: a rendered run is judged against its measured detection floor "
                "(scenarios.core.noise_floor.measure_noise_floor); pass floor="
            )
        c = replace(self.criteria, max_iterations=int(steps))
        return OutcomeRule(floored_criteria(c, floor), hold_to_end=self.hold_convergence)
