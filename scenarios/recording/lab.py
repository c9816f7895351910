"""The lab in 3-D for the recording: the MuJoCo model's primitives (tables, target, posts, the
camera housing) as :class:`Shape`, the robot's :class:`~.meshes.MeshPart`, how both are logged
as Rerun entities (static, each with its pose as the entity's transform), the cameras'
Pinholes and the whole static scene of a recording (:func:`log_scene`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import rerun as rr

from scenarios.core import palette as fg
from scenarios.recording.meshes import MeshPart

FRUSTUM_DEPTH = 0.25  # m: image-plane distance of the camera frustums (seen at 0.9 m)


def quat_xyzw(R: np.ndarray) -> np.ndarray:
    """A rotation matrix (3×3) as a unit quaternion (x, y, z, w), Rerun's order."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    return np.array([x, y, z, w])


def transform(T: np.ndarray) -> rr.Transform3D:
    """A pose T (4×4, translation in m) as a Rerun Transform3D (translation, quaternion)."""
    return rr.Transform3D(translation=T[:3, 3], quaternion=quat_xyzw(T[:3, :3]))


@dataclass(frozen=True, eq=False)
class Shape:
    """A primitive of the scene: ``kind`` box (half sizes), cylinder or capsule (radius, half
    length, along its z), at ``T`` in the world (``link`` None) or on a robot link."""

    entity: str
    kind: str
    T: np.ndarray
    size: tuple[float, ...]
    colour: tuple[int, int, int]
    link: str | None = None


SKIPPED_GEOMS = ("floor", "back_wall", "side_wall")  # they would hide the 3-D view


def scene_shapes(model, robot_prefix: str = "panda_") -> tuple[Shape, ...]:
    """The MuJoCo model's boxes, cylinders and capsules: the tables, the target (board,
    dots, cards, posts, stand) in the world, and the visual-only geoms of the robot's links
    (the wrist camera's housing) on their link. The robot's own meshes are not included."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    kinds = {
        int(mujoco.mjtGeom.mjGEOM_BOX): "box",
        int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
        int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
        int(mujoco.mjtGeom.mjGEOM_PLANE): "box",  # a finite plane (the textured target face)
    }
    out = []
    for g in range(model.ngeom):
        kind = kinds.get(int(model.geom_type[g]))
        name = model.geom(g).name or f"geom{g}"
        if kind is None or name in SKIPPED_GEOMS:
            continue
        body = model.body(int(model.geom_bodyid[g])).name
        on_robot = body.startswith(robot_prefix)
        if on_robot and (model.geom_contype[g] or model.geom_conaffinity[g]):
            continue  # collision geometry of the arm: the visual meshes draw it
        mat = int(model.geom_matid[g])
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
        T = np.eye(4)
        if on_robot:
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, model.geom_quat[g])
            T[:3, :3], T[:3, 3] = R.reshape(3, 3), model.geom_pos[g]
        else:
            T[:3, :3], T[:3, 3] = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g]
        size = tuple(float(s) for s in model.geom_size[g][: 3 if kind == "box" else 2])
        if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_PLANE):
            size = (size[0], size[1], 0.0005)
        colour = tuple(round(255 * c) for c in rgba[:3])
        out.append(Shape(name, kind, T, size, colour, body if on_robot else None))
    return tuple(out)


def log_shape(rec, path: str, s: Shape) -> None:
    """A shape as a static Rerun primitive at ``path`` (its pose as the entity's transform)."""
    rec.log(path, transform(s.T), static=True)
    if s.kind == "box":
        arch = rr.Boxes3D(half_sizes=[s.size], colors=[s.colour], fill_mode="solid")
    elif s.kind == "cylinder":
        arch = rr.Cylinders3D(
            lengths=[2 * s.size[1]], radii=[s.size[0]], colors=[s.colour], fill_mode="solid"
        )
    else:  # a capsule's axis runs from its translation along +z in Rerun
        arch = rr.Capsules3D(
            lengths=[2 * s.size[1]],
            radii=[s.size[0]],
            translations=[[0.0, 0.0, -s.size[1]]],
            colors=[s.colour],
        )
    rec.log(path, arch, static=True)


def log_part(rec, ent: str, part: MeshPart) -> None:
    """A robot part as static Rerun entity ``ent``: its pose on the link as the entity's
    transform, then its Mesh3D (vertex colours and normals) or its solid box."""
    rec.log(ent, transform(part.T_link_part), static=True)
    if part.mesh is not None:
        m = part.mesh
        rec.log(
            ent,
            rr.Mesh3D(
                vertex_positions=m.vertices,
                triangle_indices=m.triangles,
                vertex_normals=m.normals,
                vertex_colors=m.colours,
            ),
            static=True,
        )
    elif part.half_size is not None:
        rec.log(
            ent,
            rr.Boxes3D(half_sizes=[part.half_size], colors=[part.colour], fill_mode="solid"),
            static=True,
        )


def robot_links(parts, shapes) -> tuple[str, ...]:
    """The robot links that carry a mesh part or a shape (sorted): the ones to pose each step."""
    return tuple(sorted({p.link for p in parts} | {s.link for s in shapes if s.link is not None}))


def pinhole(K: np.ndarray, width: int, height: int, colour: str) -> rr.Pinhole:
    """A camera's Pinhole: K (3×3, px), W×H px, the optical frame RDF, its frustum drawn to
    :data:`FRUSTUM_DEPTH` (m) in ``colour`` (thicker for the current camera)."""
    return rr.Pinhole(
        image_from_camera=np.asarray(K, float),
        width=width,
        height=height,
        camera_xyz=rr.ViewCoordinates.RDF,
        image_plane_distance=FRUSTUM_DEPTH,
        color=fg.rgb(colour),
        line_width=0.003 if colour == fg.CURRENT else 0.002,  # m, scene units
    )


def log_scene(rec, setup) -> None:
    """The static 3-D content of a recording (``setup``: a :class:`~.recorder.RecorderSetup`):
    the world's axes (z up for the Panda, the optical frame RDF for the free camera), the
    camera's Pinhole, the desired camera with its ghost frustum, the target points, the
    robot's parts and the lab's shapes on their links or in the world, the target's plate."""
    s, panda = setup, setup.world == "panda"
    up = rr.ViewCoordinates.RIGHT_HAND_Z_UP if panda else rr.ViewCoordinates.RDF
    rec.log("world", up, static=True)
    rec.log("world/camera/image", pinhole(s.K, s.width, s.height, fg.CURRENT), static=True)
    rec.log("world/desired_camera", transform(np.asarray(s.T_world_cam_star)), static=True)
    frustum = pinhole(s.K, s.width, s.height, fg.STABLE)
    rec.log("world/desired_camera/frustum", frustum, static=True)
    rec.log(
        "world/target_points",
        rr.Points3D(
            s.target_points_world,
            radii=0.006 if panda else 0.012,
            colors=fg.rgb(fg.NEUTRAL) if panda else (235, 235, 235),
        ),
        static=True,
    )
    for part in s.mesh_parts:
        log_part(rec, f"world/robot/{part.entity}", part)
    for shape in s.shapes:
        base = "world/scene" if shape.link is None else f"world/robot/{shape.link}"
        log_shape(rec, f"{base}/{shape.entity}", shape)
    if s.target_plate is not None:
        T_world_target, (sx, sy) = s.target_plate
        rec.log("world/target", transform(np.asarray(T_world_target)), static=True)
        rec.log(
            "world/target/plate",
            rr.Boxes3D(
                half_sizes=[[sx / 2, sy / 2, 0.001]],
                centers=[[0.0, 0.0, -0.001]],
                colors=[235, 235, 235],
                fill_mode="solid",
            ),
            static=True,
        )
