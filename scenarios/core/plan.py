"""A scenario plus the run's options, resolved once into a plan the runner only executes.

:func:`make_plan` is where a :class:`scenarios.core.scenario.Scenario` stops travelling: every
choice that depends on the scenario and the options (the world and its rig factory, rendered or
ideal features, the pixel noise, the sensor and its faults, the law, the outcome rule and its
budget, K̂, the start pose, the depth source, the estimation phase) is decided here, and every
section that the world or mode cannot honour is refused here, in one line, before any work.

A rendered run's tolerances come from the detection floor measured here, on the run's own rig,
target and law (:mod:`scenarios.core.noise_floor`: a few seconds of servo with the exact depths
at the goal, deterministic, measured once per process for the same inputs).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controllers.camera import Intrinsics
from controllers.depth import as_depth_source
from controllers.errors import ConfigurationError
from controllers.estimation import ExplorationPlan
from controllers.ibvs import LawConfig
from controllers.lie import offset_pose
from controllers.outcome import Outcome, OutcomeRule
from controllers.rig import CameraRig
from controllers.sensors import FaultConfig, IdealSensor, check_noise, with_faults, with_noise
from scenarios.core.noise_floor import NoiseFloor, measure_noise_floor
from scenarios.core.scenario import Scenario


@dataclass(frozen=True)
class RunOptions:
    """Choices common to every run (the command line's). ``out`` None: write nothing (the
    result is returned); the command line writes to ``out/`` by default.

    steps: the iteration cap (None: the scenario's); seed: of every random draw;
    ideal_features: exact projection instead of rendering + OpenCV (always so for the free
    camera); record: write the .rrd; record_threaded: log from a worker thread (True) or in the
    loop itself; image_every: log the wrist image every this many steps (JPEG); noise_px: pixel
    noise σ (px; None: the scenario's); quiet: print nothing; sinks: where else the recording
    streams (scenarios.recording.RerunSinks of --save / --connect / --serve; None: only the
    .rrd in ``out``).
    """

    out: Path | None = None
    steps: int | None = None
    seed: int = 0
    ideal_features: bool = False
    record: bool = True
    record_threaded: bool = True
    image_every: int = 2
    noise_px: float | None = None
    quiet: bool = True
    sinks: object | None = None

    def __post_init__(self) -> None:
        """Every option checked when the options are made (a ConfigurationError naming it),
        not when a run first uses it."""
        import os

        from controllers.errors import InvalidInputError
        from controllers.interaction import as_integer

        try:
            if self.out is not None and (
                not isinstance(self.out, str | os.PathLike) or str(self.out) == ""
            ):
                raise ConfigurationError(f"out must name a folder (a path), got {self.out!r}")
            if self.steps is not None:
                as_integer(self.steps, "steps", 1)
            as_integer(self.seed, "seed", 0)
            as_integer(self.image_every, "image_every", 1)
            if self.noise_px is not None:
                check_noise(self.noise_px)
        except InvalidInputError as exc:
            raise ConfigurationError(f"RunOptions: {exc}") from None
        for key in ("ideal_features", "record", "record_threaded", "quiet"):
            if not isinstance(getattr(self, key), bool | np.bool_):
                raise ConfigurationError(f"{key} must be True or False, got {getattr(self, key)!r}")
        if self.sinks is not None:
            from scenarios.recording.sinks import RerunSinks  # rerun only when streaming

            if not isinstance(self.sinks, RerunSinks):
                raise ConfigurationError(
                    f"sinks must be a scenarios.recording.RerunSinks or None, got {self.sinks!r}"
                )


@dataclass(frozen=True, eq=False)
class RunPlan:
    """One run, decided (see the module docstring); everything the runner, the recorder and the
    summaries need, and nothing they would have to look up in the scenario again.

    make_rig: builds the camera rig (a MuJoCo world only for the Panda), called once;
    sensor: the feature sensor (rendered dots or the projection, noise, faults); law / rule:
    the IBVS law and the outcome rule (budget and the rendered floor's tolerances included);
    noise_floor: the rendered-detection floor measured at the goal (None: ideal features); K_hat:
    the controller's intrinsics; depth: the depth source (the scenario's guess ẑ);
    estimation: the certify-then-servo phase (None: servo straight away); target_points:
    the target in the world (n, 3) m; target_plate: (T_world_target, plate size m) of a planar
    target (None: none); image_size: (W, H) px; settings: the scenario's settings as the JSON
    summary reports them.
    """

    name: str
    description: str
    world: str
    rendered: bool
    noise_px: float
    steps: int
    seed: int
    make_rig: Callable[[], CameraRig]
    sensor: object
    law: LawConfig
    rule: OutcomeRule
    noise_floor: NoiseFloor | None
    K_hat: Intrinsics
    T_world_cam_star: np.ndarray
    T_world_cam_start: np.ndarray
    depth: object
    estimation: ExplorationPlan | None
    faults: FaultConfig | None
    expected: Outcome | None
    target_points: np.ndarray
    target_plate: tuple | None
    image_size: tuple[int, int]
    settings: dict = field(default_factory=dict)

    @property
    def features(self) -> str:
        return "rendered + OpenCV" if self.rendered else "ideal projection"


def make_plan(scn: Scenario, opts: RunOptions) -> RunPlan:
    """The plan of ``scn`` under ``opts`` (ConfigurationError, one line, before any work)."""
    steps = check_options(opts) or scn.steps
    rendered = scn.world == "panda" and scn.features == "rendered" and not opts.ideal_features
    noise = scn.noise_px if opts.noise_px is None else check_noise(opts.noise_px)
    refuse_unhonoured(scn)
    faults = scn.faults
    T_target = scn.T_world_target
    make_rig = rig_factory(scn, opts.seed)
    floor = rendered_floor(scn, make_rig) if rendered else None
    rule = scn.rule(steps, rendered, floor)
    return RunPlan(
        name=scn.name,
        description=scn.description,
        world=scn.world,
        rendered=rendered,
        noise_px=float(noise),
        steps=steps,
        seed=opts.seed,
        make_rig=make_rig,
        sensor=build_sensor(scn.camera.width, scn.camera.height, rendered, noise, faults),
        law=scn.law,
        rule=rule,
        noise_floor=floor,
        K_hat=estimated_intrinsics(scn),
        T_world_cam_star=scn.T_world_cam_star,
        T_world_cam_start=offset_pose(
            scn.T_world_cam_star, scn.initial_translation, scn.initial_rotation
        ),
        depth=as_depth_source(scn.depth),
        estimation=scn.estimation,
        faults=faults,
        expected=scn.expected,
        target_points=scn.target.points_in(T_target),
        target_plate=(T_target, scn.target.plate_size) if scn.world == "panda" else None,
        image_size=(scn.camera.width, scn.camera.height),
        settings={
            "control_period_s": scn.control_period,
            "interaction": scn.choice.value,
            "gain": repr(scn.gain),
            "intrinsics_factors": list(scn.intrinsics_factors),
            "initial_translation_m": list(scn.initial_translation),
            "initial_rotation_deg": [math.degrees(a) for a in scn.initial_rotation],
            "noise_floor": None if floor is None else floor.to_dict(),
            "criteria": rule.criteria.to_dict(),
            "hold_to_end": rule.hold_to_end,
        },
    )


#: measured floors of this process, by everything they depend on (deterministic)
_FLOORS: dict = {}


def rendered_floor(scn: Scenario, make_rig: Callable[[], CameraRig]) -> NoiseFloor:
    """The rendered-detection floor of ``scn`` at its goal (:func:`scenarios.core.noise_floor
    .measure_noise_floor` with the plain rendered sensor, the scenario's law and K̂, on a rig of
    ``make_rig``), measured once per process for the same target, pose, camera, rig and law."""
    t, K_hat = scn.target, estimated_intrinsics(scn)
    limit = None if scn.faults is None else scn.faults.joint_velocity_limit
    key = (
        t.name,
        t.style,
        t.points.tobytes(),
        t.radii.tobytes(),
        tuple(t.plate_size),
        t.texture_px,
        scn.T_world_target.tobytes(),
        scn.T_world_cam_star.tobytes(),
        repr(scn.camera),
        scn.control_period,
        repr(scn.dls),
        limit,
        repr(scn.law),
        K_hat.K.tobytes(),
    )
    if key not in _FLOORS:
        sensor = build_sensor(scn.camera.width, scn.camera.height, True, 0.0, None)
        floor = measure_noise_floor(make_rig, sensor, scn.law, scn.T_world_cam_star, K_hat)
        if len(_FLOORS) >= 64:  # a study's many layouts: keep the memo small
            _FLOORS.clear()
        _FLOORS[key] = floor
    return _FLOORS[key]


def refuse_unhonoured(scn: Scenario) -> None:
    """Refuse a section the scenario's world cannot honour (ConfigurationError, one line)."""
    faults = scn.faults
    if faults is not None and not isinstance(faults, FaultConfig):
        raise ConfigurationError(f"{scn.name}: faults must be a FaultConfig, got {faults!r}")
    if scn.estimation is not None and not isinstance(scn.estimation, ExplorationPlan):
        raise ConfigurationError(
            f"{scn.name}: estimation must be a controllers.estimation.ExplorationPlan, "
            f"got {scn.estimation!r}"
        )
    if scn.world == "panda":
        if scn.integrator != "exp":
            raise ConfigurationError(
                f"{scn.name}: integrator = {scn.integrator!r} is the free camera's pose update; "
                'the Panda moves by its joints (remove it, or world = "free_camera")'
            )
        return
    if scn.features == "rendered":
        raise ConfigurationError(
            f'{scn.name}: features = "rendered" needs the Panda\'s rendered wrist camera; the '
            'free camera has ideal features only (features = "ideal")'
        )
    if faults is not None and faults.joint_velocity_limit is not None:
        raise ConfigurationError(
            f"{scn.name}: [faults] joint_velocity_limit is a fault of the Panda's joint drives; "
            "the free camera has none"
        )


def check_options(opts: RunOptions) -> int | None:
    """The step override of valid options (RunOptions checks itself when made)."""
    if not isinstance(opts, RunOptions):
        raise ConfigurationError(f"options must be a RunOptions, got {opts!r}")
    return None if opts.steps is None else int(opts.steps)


def estimated_intrinsics(scn: Scenario) -> Intrinsics:
    """K̂: the scenario's camera intrinsics with fx, fy, cx, cy multiplied by its factors."""
    fx, fy, cx, cy = scn.intrinsics_factors
    return scn.camera.intrinsics.scaled(fx=fx, fy=fy, cx=cx, cy=cy)


def rig_factory(scn: Scenario, seed: int) -> Callable[[], CameraRig]:
    """A function that builds the scenario's camera rig (the MuJoCo world only for the Panda)."""
    if scn.world == "free_camera":
        from sim.free_camera import FreeCamera

        points = scn.target.points_in(scn.T_world_target)
        cam, period, integrator = scn.camera, scn.control_period, scn.integrator

        def free_camera() -> CameraRig:
            return FreeCamera(points, cam.intrinsics, cam.width, cam.height, period, integrator)

        return free_camera
    from sim.world import WorldConfig

    config = WorldConfig(
        target=scn.target,
        T_world_target=scn.T_world_target,
        camera=scn.camera,
        control_period=scn.control_period,
        seed=seed,
    )
    dls, faults = scn.dls, scn.faults
    limit = None if faults is None else faults.joint_velocity_limit

    def panda() -> CameraRig:
        from sim.panda_rig import PandaRig, build_kinematics
        from sim.world import World

        return PandaRig(World(config), build_kinematics(), dls, joint_velocity_limit=limit)

    return panda


def build_rig(scn: Scenario, seed: int = 0) -> CameraRig:
    """The camera rig the scenario names, built now."""
    return rig_factory(scn, seed)()


def build_sensor(width: int, height: int, rendered: bool, noise_px: float, faults):
    """Rendered dots through OpenCV (a W×H image) or the exact projection, plus pixel noise σ
    (px), behind the fault wrappers (controllers.sensors.with_faults)."""
    if rendered:
        from sim.dot_sensor import DotSensor
        from sim.gl import require_rendering

        require_rendering()  # a bad MUJOCO_GL is said before any work
        return with_faults(with_noise(DotSensor(width, height), noise_px), faults)
    return with_faults(with_noise(IdealSensor(), noise_px), faults)
