"""The MuJoCo scene, built in code with ``mujoco.MjSpec`` from the example-robot-data URDF.

World frame: the robot base ``panda_link0`` is at the world origin with identity orientation
(exactly as in the Pinocchio model loaded from the same URDF), z up. The robot stands on a
table whose top is the plane z = 0; the floor is at z = :data:`FLOOR_Z`; the target stands on a
second table in front of the robot (+x).

Wrist camera ``wrist_cam``: rigidly attached to ``panda_hand``, looking along the gripper axis
(hand +z), offset sideways along hand +x so that the (open, fixed) fingers stay out of view for
fovy up to ~80°. :data:`T_HAND_CAM` is the pose of its OPTICAL frame (x right, y down,
z forward) in the ``panda_hand`` frame; the MuJoCo camera frame is rotated from it by
``controllers.camera.R_MJCAM_CAM``.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from controllers.camera import R_MJCAM_CAM, Intrinsics
from controllers.errors import ConfigurationError
from sim.geometry import as_transform, look_at_optical
from sim.gl import mujoco
from sim.robot_description import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    HAND_LINK,
    panda_urdf_path,
    resolve_package_uri,
)
from sim.targets import Target, TargetStyle, texture_image, texture_shape

#: Pose of the OPTICAL wrist-camera frame in the ``panda_hand`` frame (4×4, metres).
#: Position (0.065, 0, 0.05): beside the hand casing (|x| ≤ 0.032) on the side away from the
#: fingers' travel (they move along hand ±y); axes: x_cam = hand +y, y_cam = hand −x,
#: z_cam = hand +z (the gripper axis). The fingers appear below the image for fovy ≲ 80°.
T_HAND_CAM = np.array(
    [
        [0.0, -1.0, 0.0, 0.065],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.05],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
T_HAND_CAM.setflags(write=False)

WRIST_CAMERA = "wrist_cam"
OVERVIEW_CAMERA = "overview"
TARGET_BODY = "target"
#: Height of the floor below the robot's table top (z = 0 is the base of the robot).
FLOOR_Z = -0.75
#: Finger opening (each finger, metres): fully open, held fixed.
FINGER_OPENING = 0.04

# Joint-space dynamics (per arm joint): realistic Panda-like values (URDF damping 0.003 and zero
# armature make the arm twitchy). Velocity servo gains kv (N·m·s/rad).
_ARMATURE = (0.1, 0.1, 0.1, 0.1, 0.05, 0.05, 0.05)
_DAMPING = (1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5)
_KV = (400.0, 400.0, 300.0, 300.0, 100.0, 100.0, 60.0)


@dataclass(frozen=True)
class CameraConfig:
    """Wrist camera: vertical field of view (degrees) and image size (pixels)."""

    width: int = 640
    height: int = 480
    fovy_deg: float = 60.0

    def __post_init__(self) -> None:
        if not (isinstance(self.width, int) and isinstance(self.height, int)):
            raise ConfigurationError("camera width/height must be ints")
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ConfigurationError(f"image size out of range: {self.width}x{self.height}")
        if not (1.0 < self.fovy_deg < 150.0):
            raise ConfigurationError(f"fovy_deg must be in (1, 150), got {self.fovy_deg}")

    @property
    def intrinsics(self) -> Intrinsics:
        """The pinhole K of this camera (``Intrinsics.from_fovy``: half-pixel-correct centre)."""
        return Intrinsics.from_fovy(self.fovy_deg, self.width, self.height)


def _mat2quat(R: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _robot_spec() -> mujoco.MjSpec:
    """The Panda URDF as an MjSpec: STL collision meshes (the DAE visuals cannot be decoded)."""
    root = ET.parse(panda_urdf_path()).getroot()
    for link in root.findall("link"):
        for visual in link.findall("visual"):
            link.remove(visual)
    for mesh in root.iter("mesh"):
        mesh.set("filename", str(resolve_package_uri(mesh.get("filename", ""))))
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    spec.compiler.discardvisual = False
    spec.compiler.fusestatic = False
    return spec


def _material(spec: mujoco.MjSpec, name: str, rgba, texture: str | None = None, **kw) -> str:
    mat = spec.add_material(name=name, rgba=list(rgba))
    mat.specular = kw.get("specular", 0.1)
    mat.shininess = kw.get("shininess", 0.1)
    mat.reflectance = kw.get("reflectance", 0.0)
    mat.emission = kw.get("emission", 0.0)
    if texture is not None:
        tex = [""] * len(mat.textures)
        tex[int(mujoco.mjtTextureRole.mjTEXROLE_RGB)] = texture
        mat.textures = tex
        mat.texrepeat = list(kw.get("texrepeat", (1.0, 1.0)))
        mat.texuniform = kw.get("texuniform", False)
    return name


def _visual_geom(body, **kw):
    g = body.add_geom(**kw)
    g.contype = 0
    g.conaffinity = 0
    return g


def _configure_robot(spec: mujoco.MjSpec, q_fingers: float) -> None:
    # Fingers held fixed: remove their joints (and the mimic equality) and open them.
    for eq in list(spec.equalities):
        spec.delete(eq)
    for name, sign in zip(FINGER_JOINT_NAMES, (1.0, -1.0)):
        joint = spec.joint(name)
        body = joint.parent
        body.pos = np.asarray(body.pos) + sign * q_fingers * np.array([0.0, 1.0, 0.0])
        spec.delete(joint)
    for i, name in enumerate(ARM_JOINT_NAMES):
        joint = spec.joint(name)
        if joint is None:
            raise ConfigurationError(f"URDF has no joint {name!r}")
        joint.armature = _ARMATURE[i]
        damping = np.zeros(len(np.atleast_1d(joint.damping)))
        damping[0] = _DAMPING[i]
        joint.damping = damping if damping.size > 1 else float(damping[0])
        joint.frictionloss = 0.0
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        vel = _URDF_VELOCITY_LIMITS[name]
        eff = _URDF_EFFORT_LIMITS[name]
        act = spec.add_actuator(name=f"{name}_vel", target=name)
        act.trntype = mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_velocity(kv=_KV[i])
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-vel, vel]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-eff, eff]
    for body in spec.bodies:
        if body.name != "world" and body.name != "panda_link0":
            body.gravcomp = 1.0
    grey = _material(spec, "robot_white", (0.92, 0.92, 0.92, 1.0), specular=0.3, shininess=0.4)
    dark = _material(spec, "robot_dark", (0.15, 0.15, 0.15, 1.0), specular=0.3, shininess=0.4)
    for geom in spec.geoms:
        parent = geom.parent.name
        geom.material = (
            dark if parent in ("panda_link7", "panda_leftfinger", "panda_rightfinger") else grey
        )


def _urdf_limits() -> tuple[dict[str, float], dict[str, float]]:
    root = ET.parse(panda_urdf_path()).getroot()
    vel, eff = {}, {}
    for joint in root.findall("joint"):
        lim = joint.find("limit")
        if lim is not None and joint.get("name") in ARM_JOINT_NAMES:
            vel[joint.get("name")] = float(lim.get("velocity"))
            eff[joint.get("name")] = float(lim.get("effort"))
    return vel, eff


_URDF_VELOCITY_LIMITS, _URDF_EFFORT_LIMITS = _urdf_limits()


def _add_wrist_camera(spec: mujoco.MjSpec, camera: CameraConfig) -> None:
    hand = spec.body(HAND_LINK)
    R_hand_mjcam = T_HAND_CAM[:3, :3] @ R_MJCAM_CAM
    cam = hand.add_camera(name=WRIST_CAMERA)
    cam.pos = T_HAND_CAM[:3, 3].copy()
    cam.quat = _mat2quat(R_hand_mjcam)
    cam.fovy = camera.fovy_deg
    # A camera housing behind the optical centre (visual only, outside the view frustum).
    housing = _material(spec, "camera_housing", (0.1, 0.1, 0.12, 1.0))
    p = T_HAND_CAM[:3, 3] + np.array([0.0, 0.0, -0.022])
    _visual_geom(
        hand,
        name="wrist_cam_housing",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.013, 0.045, 0.02],
        pos=p,
        material=housing,
    )
    _visual_geom(
        hand,
        name="wrist_cam_bracket",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.012, 0.02, 0.012],
        pos=[0.042, 0.0, p[2]],
        material=housing,
    )


def _add_lab(spec: mujoco.MjSpec, target_xy: np.ndarray) -> None:
    wb = spec.worldbody
    spec.add_texture(
        name="floor_tex",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=512,
        height=512,
        rgb1=[0.32, 0.34, 0.36],
        rgb2=[0.38, 0.40, 0.42],
    )
    floor = _material(
        spec,
        "floor",
        (1, 1, 1, 1),
        texture="floor_tex",
        texrepeat=(6, 6),
        texuniform=True,
        reflectance=0.0,
    )
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        width=256,
        height=256,
        rgb1=[0.75, 0.78, 0.82],
        rgb2=[0.35, 0.38, 0.42],
    )
    wb.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[4, 4, 0.05],
        pos=[0, 0, FLOOR_Z],
        material=floor,
    )
    wall = _material(spec, "wall", (0.80, 0.80, 0.76, 1.0), specular=0.0)
    _visual_geom(
        wb,
        name="back_wall",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, 3.0, 1.4],
        pos=[3.0, 0, FLOOR_Z + 1.4],
        material=wall,
    )
    _visual_geom(
        wb,
        name="side_wall",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[3.0, 0.02, 1.4],
        pos=[0, 3.0, FLOOR_Z + 1.4],
        material=wall,
    )
    wood = _material(spec, "table_top", (0.55, 0.42, 0.30, 1.0), specular=0.1)
    metal = _material(spec, "table_leg", (0.25, 0.25, 0.27, 1.0), specular=0.4)

    def table(name: str, cx: float, cy: float, hx: float, hy: float) -> None:
        wb.add_geom(
            name=f"{name}_top",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[hx, hy, 0.02],
            pos=[cx, cy, -0.02],
            material=wood,
        )
        leg_h = (-0.04 - FLOOR_Z) / 2
        for sx in (-1, 1):
            for sy in (-1, 1):
                wb.add_geom(
                    name=f"{name}_leg_{sx}{sy}",
                    type=mujoco.mjtGeom.mjGEOM_BOX,
                    size=[0.025, 0.025, leg_h],
                    pos=[cx + sx * (hx - 0.05), cy + sy * (hy - 0.05), FLOOR_Z + leg_h],
                    material=metal,
                )

    table("robot_table", 0.05, 0.0, 0.40, 0.35)
    table("target_table", float(target_xy[0]), float(target_xy[1]), 0.35, 0.45)
    light = wb.add_light(name="ceiling", pos=[0.8, -0.6, 2.2], dir=[0.0, 0.2, -1.0])
    light.castshadow = False  # shadows cost ~40 ms/frame on llvmpipe: overview only
    light.diffuse = [0.55, 0.55, 0.55]
    light.specular = [0.1, 0.1, 0.1]
    fill = wb.add_light(name="fill", pos=[-0.5, 0.5, 1.8], dir=[0.6, -0.2, -0.6])
    fill.castshadow = False
    fill.diffuse = [0.35, 0.35, 0.35]
    fill.specular = [0.0, 0.0, 0.0]


def _add_target(spec: mujoco.MjSpec, target: Target, T_world_target: np.ndarray) -> None:
    T = as_transform(T_world_target, "T_world_target")
    body = spec.worldbody.add_body(name=TARGET_BODY, pos=T[:3, 3], quat=_mat2quat(T[:3, :3]))
    w, h = target.plate_size
    white = _material(
        spec, "target_white", (0.95, 0.95, 0.95, 1.0), specular=0.0, shininess=0.0, emission=0.25
    )
    black = _material(spec, "target_black", (0.02, 0.02, 0.02, 1.0), specular=0.0, shininess=0.0)
    grey = _material(spec, "target_stand", (0.35, 0.35, 0.38, 1.0), specular=0.3)
    if target.style is TargetStyle.TEXTURE:
        rows, cols = texture_shape(target)
        img = texture_image(target)
        tex = spec.add_texture(
            name="target_tex",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            width=cols,
            height=rows,
            nchannel=3,
        )
        tex.data = np.ascontiguousarray(img).tobytes()
        plate = _material(
            spec,
            "target_plate",
            (1, 1, 1, 1),
            texture="target_tex",
            specular=0.0,
            shininess=0.0,
            emission=0.25,
        )
        _visual_geom(
            body,
            name="target_face",
            type=mujoco.mjtGeom.mjGEOM_PLANE,
            size=[w / 2, h / 2, 0.01],
            pos=[0, 0, 0],
            material=plate,
        )
        back_z = 0.0
    else:
        _visual_geom(
            body,
            name="target_face",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[w / 2, h / 2, 0.001],
            pos=[0, 0, -0.001],
            material=white,
        )
        for i, (p, r) in enumerate(zip(target.points, target.radii)):
            card = 2.2 * r
            z_card = p[2] - 0.001  # card front face 1 mm behind the disc face
            _visual_geom(
                body,
                name=f"dot{i}_disc",
                type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                size=[r, 0.0005],
                pos=[p[0], p[1], p[2] - 0.0005],
                material=black,
            )
            _visual_geom(
                body,
                name=f"dot{i}_card",
                type=mujoco.mjtGeom.mjGEOM_BOX,
                size=[card, card, 0.002],
                pos=[p[0], p[1], z_card - 0.002],
                material=white,
            )
            post_len = z_card - 0.004
            if post_len > 1e-4:
                _visual_geom(
                    body,
                    name=f"dot{i}_post",
                    type=mujoco.mjtGeom.mjGEOM_CYLINDER,
                    size=[0.35 * r, post_len / 2],
                    pos=[p[0], p[1], post_len / 2],
                    material=grey,
                )
        back_z = -0.002
    # Backing board and a stand down to the target table top (world z = 0).
    _visual_geom(
        body,
        name="target_board",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[w / 2 + 0.01, h / 2 + 0.01, 0.006],
        pos=[0, 0, back_z - 0.007],
        material=grey,
    )
    foot_t = -T[:3, :3].T @ np.array([0.0, 0.0, T[2, 3]])  # vector to the table top, target frame
    length = float(np.linalg.norm(foot_t))
    if length > 0.05:
        mid = foot_t / 2 + np.array([0.0, 0.0, back_z - 0.03])
        direction = foot_t / length
        _visual_geom(
            body,
            name="target_post",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            size=[0.015, length / 2],
            pos=mid,
            quat=_mat2quat(_z_to(direction)),
            material=grey,
        )


def _z_to(d: np.ndarray) -> np.ndarray:
    """A rotation taking +z to the unit vector d."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    c = float(np.dot(z, d))
    if np.linalg.norm(v) < 1e-9:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def _add_overview_camera(spec: mujoco.MjSpec, target_pos: np.ndarray) -> None:
    look = 0.5 * (np.array([0.3, 0.0, 0.35]) + target_pos)
    eye = look + np.array([-0.35, -1.9, 0.75])
    T = look_at_optical(eye, look)
    cam = spec.worldbody.add_camera(
        name=OVERVIEW_CAMERA, pos=eye, quat=_mat2quat(T[:3, :3] @ R_MJCAM_CAM)
    )
    cam.fovy = 50.0


def build_spec(
    target: Target,
    T_world_target: np.ndarray,
    camera: CameraConfig = CameraConfig(),
    timestep: float = 0.002,
    overview_size: tuple[int, int] = (1280, 960),
) -> mujoco.MjSpec:
    """The full scene as an MjSpec (robot at the origin, camera, lab, target)."""
    if not (1e-4 <= timestep <= 0.01):
        raise ConfigurationError(f"timestep must be in [1e-4, 0.01] s, got {timestep}")
    T_world_target = as_transform(T_world_target, "T_world_target")
    spec = _robot_spec()
    spec.modelname = "panda_ibvs_world"
    spec.option.timestep = timestep
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    _configure_robot(spec, FINGER_OPENING)
    _add_wrist_camera(spec, camera)
    _add_lab(spec, T_world_target[:2, 3] + np.array([0.10, 0.0]))
    _add_target(spec, target, T_world_target)
    _add_overview_camera(spec, T_world_target[:3, 3])
    spec.visual.global_.offwidth = max(camera.width, overview_size[0])
    spec.visual.global_.offheight = max(camera.height, overview_size[1])
    # No multisampling for the wrist camera (4× MSAA costs ~20 ms/frame on llvmpipe; the
    # texture's mipmapped filtering already anti-aliases the dots). Overview renders add it.
    spec.visual.quality.offsamples = 0
    spec.visual.quality.shadowsize = 2048
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.visual.map.znear = 0.005  # × extent: near plane ~1 cm
    return spec


def build_model(
    target: Target,
    T_world_target: np.ndarray,
    camera: CameraConfig = CameraConfig(),
    timestep: float = 0.002,
) -> mujoco.MjModel:
    """Compile :func:`build_spec`."""
    return build_spec(target, T_world_target, camera, timestep).compile()


#: Default desired camera: at :data:`DEFAULT_CAMERA_EYE`, looking along world +x tilted
#: :data:`DEFAULT_CAMERA_PITCH_DEG` downwards, 0.9 m from the target centre (a comfortable
#: configuration: every joint ≥ 1.2 rad from its limits, see :data:`Q_VIEW`).
DEFAULT_CAMERA_EYE = np.array([0.60, 0.0, 0.75])
DEFAULT_CAMERA_PITCH_DEG = 40.0
DEFAULT_DISTANCE = 0.9


def default_T_world_cam(
    eye: np.ndarray = DEFAULT_CAMERA_EYE, pitch_deg: float = DEFAULT_CAMERA_PITCH_DEG
) -> np.ndarray:
    """The default desired OPTICAL camera pose: looking forward (+x) and down by ``pitch_deg``."""
    a = math.radians(pitch_deg)
    eye = np.asarray(eye, dtype=float)
    return look_at_optical(eye, eye + np.array([math.cos(a), 0.0, -math.sin(a)]))


def default_T_world_target(distance: float = DEFAULT_DISTANCE) -> np.ndarray:
    """The target faced by :func:`default_T_world_cam` at ``distance``: on the target table,
    tilted back (its normal points at the camera), x_target = −y_world."""
    from sim.targets import T_world_target_facing

    return T_world_target_facing(default_T_world_cam(), distance)


#: A comfortable configuration (rad) whose wrist camera is at :func:`default_T_world_cam`
#: (to ~1 mm; refine with :func:`sim.ik.solve_camera_ik`).
Q_VIEW = np.array([0.0, -0.270, 0.0, -1.860, 0.0, 2.470, 0.785])
Q_VIEW.setflags(write=False)
