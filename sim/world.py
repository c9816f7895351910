"""The simulated world the closed loop drives: joint-velocity commands in, observations out.

Small interface::

    world = World(WorldConfig(target=..., T_world_target=..., q0=...))
    obs = world.reset()                       # deterministic: same config → same run
    obs = world.step(qdot_cmd)                # hold qdot_cmd (7,) for one control period
    obs.image, obs.q, obs.dq, obs.T_world_cam # wrist image (optical-frame pose, 4×4)
    proj = world.project_target()             # exact pixels + true depths Z (evaluation)

All state lives in the World's private ``MjData``; joints are addressed by the names in
``sim.robot_description.ARM_JOINT_NAMES``. After every change of state the kinematics are
recomputed (``mj_forward``) so images, camera poses and projections describe the same state.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from controllers.arrays import readonly
from controllers.camera import R_MJCAM_CAM, Intrinsics, in_image, project_to_pixels
from controllers.errors import (
    ConfigurationError,
    InvalidInputError,
    NonFiniteError,
    RenderingUnavailableError,
    ShapeMismatchError,
)
from controllers.lie import invert
from sim.geometry import as_transform, make_transform, transform_points
from sim.gl import GL_HELP, mujoco, require_rendering
from sim.robot_description import ARM_JOINT_NAMES, HAND_LINK
from sim.scene import (
    OVERVIEW_CAMERA,
    Q_VIEW,
    WRIST_CAMERA,
    CameraConfig,
    build_spec,
    default_T_world_target,
)
from sim.targets import Target, planar_dot_target


def _vec7(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (len(ARM_JOINT_NAMES),):
        raise ShapeMismatchError(f"{name} must have shape (7,), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{name} holds NaN or inf")
    return a.copy()


@dataclass(frozen=True, eq=False)
class WorldConfig:
    """Everything that defines a world. Defaults: planar target 0.9 m ahead, ready pose."""

    target: Target = field(default_factory=planar_dot_target)
    T_world_target: np.ndarray = field(default_factory=default_T_world_target)
    q0: np.ndarray = field(default_factory=lambda: Q_VIEW.copy())
    camera: CameraConfig = field(default_factory=CameraConfig)
    control_period: float = 0.02
    timestep: float = 0.002
    seed: int = 0
    #: std of Gaussian noise added to the *reported* joint positions (rad); 0 = exact.
    q_noise_std: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "T_world_target", readonly(as_transform(self.T_world_target)))
        object.__setattr__(self, "q0", readonly(_vec7(self.q0, "q0")))
        if not isinstance(self.target, Target):
            raise ConfigurationError("target must be a sim.targets.Target")
        if not (1e-4 <= self.timestep <= 0.01):
            raise ConfigurationError(f"timestep must be in [1e-4, 0.01] s, got {self.timestep}")
        n = self.control_period / self.timestep
        if self.control_period <= 0 or abs(n - round(n)) > 1e-6:
            raise ConfigurationError(
                f"control_period {self.control_period} must be a positive multiple of the "
                f"timestep {self.timestep}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer):
            raise ConfigurationError(f"seed must be an integer ≥ 0, got {self.seed!r}")
        if self.seed < 0:
            raise ConfigurationError(f"seed must be ≥ 0, got {self.seed}")
        if not self.q_noise_std >= 0:
            raise ConfigurationError(f"q_noise_std must be >= 0, got {self.q_noise_std}")


@dataclass(frozen=True, eq=False)
class Observation:
    """What the robot knows at ``time``: joint state, wrist image and (true) camera pose.

    ``q``, ``dq`` (7,) in ARM_JOINT_NAMES order; ``image`` (H, W, 3) uint8 or None when not
    rendered; ``T_world_cam`` pose of the OPTICAL wrist-camera frame (x right, y down, z forward).
    """

    time: float
    q: np.ndarray
    dq: np.ndarray
    image: np.ndarray | None
    T_world_cam: np.ndarray


@dataclass(frozen=True, eq=False)
class Projection:
    """Exact projection of the target's points through K and the true camera pose.

    ``pixels`` (n, 2) (u right, v down), ``depths`` Z (n,) in the optical frame,
    ``points_cam`` (n, 3); ``in_view`` (n,) True where Z > 0 and the dot lies fully inside
    the image (its projected radius away from the border).
    """

    pixels: np.ndarray
    depths: np.ndarray
    points_cam: np.ndarray
    in_view: np.ndarray


class World:
    """A MuJoCo Panda with a wrist camera looking at a target. See the module docstring."""

    def __init__(self, config: WorldConfig = WorldConfig()) -> None:
        self._config = config
        self._spec = build_spec(
            config.target, config.T_world_target, config.camera, config.timestep
        )
        self._model = self._spec.compile()
        self._data = mujoco.MjData(self._model)
        m = self._model
        self._qadr = np.array([m.joint(n).qposadr[0] for n in ARM_JOINT_NAMES])
        self._dadr = np.array([m.joint(n).dofadr[0] for n in ARM_JOINT_NAMES])
        self._act = np.array([m.actuator(f"{n}_vel").id for n in ARM_JOINT_NAMES])
        self._cam_id = m.camera(WRIST_CAMERA).id
        self._hand_id = m.body(HAND_LINK).id
        self._n_sub = round(config.control_period / config.timestep)
        self._intrinsics = config.camera.intrinsics
        self._renderers: dict[tuple[int, int, bool, bool], mujoco.Renderer] = {}
        self._rng = np.random.default_rng(config.seed)
        self.reset()

    # --- configuration (read-only) -------------------------------------------------------
    @property
    def config(self) -> WorldConfig:
        return self._config

    @property
    def joint_names(self) -> tuple[str, ...]:
        return ARM_JOINT_NAMES

    @property
    def intrinsics(self) -> Intrinsics:
        """Pinhole intrinsics of the wrist camera (true values)."""
        return self._intrinsics

    @property
    def K(self) -> np.ndarray:
        return self._intrinsics.K

    @property
    def joint_limits(self) -> np.ndarray:
        """(7, 2) lower/upper joint limits (rad, from the URDF)."""
        m = self._model
        return np.array([m.jnt_range[m.joint(n).id] for n in ARM_JOINT_NAMES])

    @property
    def velocity_limits(self) -> np.ndarray:
        """(7,) joint velocity limits (rad/s): commands are clipped to them by the actuators."""
        return self._model.actuator_ctrlrange[self._act, 1].copy()

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MjModel (treat as read-only)."""
        return self._model

    @property
    def time(self) -> float:
        return float(self._data.time)

    # --- state ---------------------------------------------------------------------------
    def reset(self, q0: np.ndarray | None = None, render: bool = False) -> Observation:
        """Back to rest at ``q0`` (default: the config's), time 0, noise generator re-seeded."""
        q0 = self._config.q0 if q0 is None else _vec7(q0, "q0")
        lim = self.joint_limits
        if np.any(q0 < lim[:, 0]) or np.any(q0 > lim[:, 1]):
            raise InvalidInputError(f"q0 outside the joint limits: {q0}")
        mujoco.mj_resetData(self._model, self._data)
        self._data.qpos[self._qadr] = q0
        self._data.ctrl[:] = 0.0
        mujoco.mj_forward(self._model, self._data)
        self._rng = np.random.default_rng(self._config.seed)
        return self.observe(render=render)

    def step(
        self, qdot_cmd: np.ndarray, duration: float | None = None, render: bool = False
    ) -> Observation:
        """Hold the joint-velocity command (7,) (rad/s, clipped to the limits) for ``duration``.

        ``duration`` defaults to the control period and must be a multiple of the timestep.
        Returns the observation at the end (rendered if ``render``).
        """
        cmd = _vec7(qdot_cmd, "qdot_cmd")
        dt = self._config.timestep
        duration = self._config.control_period if duration is None else float(duration)
        n = duration / dt
        if duration <= 0 or abs(n - round(n)) > 1e-6:
            raise InvalidInputError(f"duration {duration} must be a positive multiple of {dt}")
        self._data.ctrl[self._act] = cmd
        mujoco.mj_step(self._model, self._data, nstep=round(n))
        mujoco.mj_forward(self._model, self._data)  # poses of the *current* state
        return self.observe(render=render)

    def observe(self, render: bool = True) -> Observation:
        q = self._data.qpos[self._qadr].copy()
        if self._config.q_noise_std > 0:
            q = q + self._rng.normal(0.0, self._config.q_noise_std, size=q.shape)
        image = self.render_wrist() if render else None
        if image is not None:
            image.setflags(write=False)
        return Observation(
            time=float(self._data.time),
            q=readonly(q),
            dq=readonly(self._data.qvel[self._dadr]),
            image=image,
            T_world_cam=readonly(self.T_world_cam()),
        )

    @property
    def q(self) -> np.ndarray:
        """True joint positions (7,)."""
        return self._data.qpos[self._qadr].copy()

    @property
    def dq(self) -> np.ndarray:
        return self._data.qvel[self._dadr].copy()

    # --- poses ---------------------------------------------------------------------------
    def T_world_cam(self) -> np.ndarray:
        """Pose of the OPTICAL wrist-camera frame in the world (R = R_world_mjcam @ R_MJCAM_CAM)."""
        d = self._data
        R_world_mjcam = d.cam_xmat[self._cam_id].reshape(3, 3)
        return make_transform(R_world_mjcam @ R_MJCAM_CAM, d.cam_xpos[self._cam_id])

    def T_world_hand(self) -> np.ndarray:
        d = self._data
        return make_transform(d.xmat[self._hand_id].reshape(3, 3), d.xpos[self._hand_id])

    @property
    def T_world_target(self) -> np.ndarray:
        return self._config.T_world_target.copy()

    def T_world_cam_facing_target(
        self, distance: float, roll: float = 0.0, offset: tuple[float, float] = (0.0, 0.0)
    ) -> np.ndarray:
        """A desired camera pose: facing the target centre from ``distance`` (see sim.targets)."""
        from sim.targets import T_target_cam_facing

        return self._config.T_world_target @ T_target_cam_facing(distance, roll, offset)

    # --- exact features ------------------------------------------------------------------
    def project_target(self, T_world_cam: np.ndarray | None = None) -> Projection:
        """Exact pixels and depths of the target points (current pose, or a given optical pose)."""
        T = self.T_world_cam() if T_world_cam is None else as_transform(T_world_cam)
        tgt = self._config.target
        P = transform_points(invert(T) @ self._config.T_world_target, tgt.points)
        uv, Z = project_to_pixels(P, self.K)
        with np.errstate(divide="ignore", invalid="ignore"):
            margin = self.K[1, 1] * tgt.radii / Z + 0.5  # a dot cut by the border is not seen
        cam = self._config.camera
        in_view = in_image(uv, Z, cam.width, cam.height, margin)
        return Projection(
            pixels=readonly(uv), depths=readonly(Z), points_cam=readonly(P), in_view=in_view
        )

    # --- rendering -----------------------------------------------------------------------
    def _renderer(
        self, width: int, height: int, depth: bool, pretty: bool = False
    ) -> mujoco.Renderer:
        key = (width, height, depth, pretty)
        r = self._renderers.get(key)
        if r is None:
            q = self._model.vis.quality
            samples = q.offsamples
            q.offsamples = 4 if pretty else samples
            try:
                r = _make_renderer(self._model, width, height)
            finally:
                q.offsamples = samples
            if depth:
                r.enable_depth_rendering()
            self._renderers[key] = r
        return r

    def render_wrist(self) -> np.ndarray:
        """The wrist-camera image (H, W, 3) uint8 of the current state."""
        cam = self._config.camera
        r = self._renderer(cam.width, cam.height, False)
        r.update_scene(self._data, camera=self._cam_id)
        return r.render()

    def render_depth(self) -> np.ndarray:
        """Depth image (H, W) float32: metric Z along the optical axis (the optical-frame z)."""
        cam = self._config.camera
        r = self._renderer(cam.width, cam.height, True)
        r.update_scene(self._data, camera=self._cam_id)
        return r.render().astype(np.float32)

    def render_overview(self, width: int = 1280, height: int = 960) -> np.ndarray:
        """An image of the whole scene from the fixed overview camera."""
        gw, gh = self._model.vis.global_.offwidth, self._model.vis.global_.offheight
        if width > gw or height > gh:
            raise InvalidInputError(f"overview size must be <= {gw}x{gh}")
        r = self._renderer(width, height, False, pretty=True)
        m = self._model
        light = m.light("ceiling").id
        m.light_castshadow[light] = 1  # shadows for the overview only (slow on llvmpipe)
        try:
            r.update_scene(self._data, camera=OVERVIEW_CAMERA)
            return r.render()
        finally:
            m.light_castshadow[light] = 0

    def close(self) -> None:
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    import os

    require_rendering()  # a bad MUJOCO_GL is told here, when rendering is first needed
    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as exc:  # GL platform missing / broken: ImportError, RuntimeError, ...
        gl = os.environ.get("MUJOCO_GL")
        raise RenderingUnavailableError(GL_HELP.format(gl=gl, err=exc)) from exc
