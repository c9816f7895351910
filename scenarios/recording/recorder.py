"""Rerun recording of a closed-loop run: one recorder and one layout for both worlds (the
MuJoCo Panda and the free-flying camera, which simply has no robot).

Entity paths (hierarchical, as in Rerun's own examples):

    world/robot/<link>/<part>        the Panda's visual meshes (example-robot-data .dae, with
                                     their colours), posed each step (Transform3D per link)
    world/scene/<geom>               tables, target board, dots, cards and posts (static, MuJoCo)
    world/target/plate               the target's plate (static, in the target frame)
    world/target_points              the target's feature points in the world (static)
    world/desired_camera             T_world_cam* with a ghost frustum (green): the goal
    world/camera                     T_world_cam, the optical frame (x right, y down, z forward)
    world/camera/image               Pinhole (K, RDF) + the wrist image (JPEG); annotation
                                     context: class 1 desired s*, 2 current s, 3 trail
    world/camera/image/desired       s* (pixels, static, labelled 1 … n)
    world/camera/image/current       s(t) (pixels, unlabelled)
    world/camera/image/trails        past s(t), one polyline per point
    plots/feature_error_log10/…      log10 ‖s − s*‖ (px): norm and one series per point
    plots/feature_error/…            the same, linear (px)
    plots/twist                      camera twist (optical frame): ν (mm/s) and ω (deg/s),
                                     two views of the one entity
    plots/joint_velocity             q̇ (deg/s), one series per joint (the Panda only)
    plots/pose_error/translation     (mm); plots/pose_error/rotation: θu (deg)
    plots/prediction                 Re eig(Q) at s* (red > 0) and the zero line
    summary                          Markdown: the prediction from step 0, the outcome at its step
    events                           TextLog: prediction (step 0), closest approach, left the
                                     goal, the outcome (at their steps)

Timelines: ``step`` (iteration) and ``sim_time`` (simulated seconds). Units: mm and degrees,
as in the figures. The wrist image is logged every ``image_every`` steps (JPEG); everything
else every step. Logging runs in a worker thread so the control loop only hands over arrays;
:meth:`RunRecorder.close` (also on an exception or Ctrl-C, via the context manager) drains the
queue, logs the events only known at the end (at their own steps) and flushes the file.

Rerun's script conventions: :func:`add_rerun_args` adds ``--save``, ``--connect``, ``--serve``
(``rr.script_add_args``); :func:`rerun_sinks` turns them into :class:`RerunSinks`, which a
recorder streams to beside its default ``.rrd``; :func:`teardown` is ``rr.script_teardown``.
"""

from __future__ import annotations

import queue
import threading
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controllers.errors import ConfigurationError
from controllers.lie import invert, offset_pose
from controllers.outcome import DEPARTURE_FACTOR, Outcome, departure_iteration
from scenarios.core import palette as fg

TRAIL_EVERY = 5  # steps between trail updates
TRAIL_VERTICES = 120  # at most this many vertices per trail polyline
FLUSH_EVERY = 25  # steps of numeric series buffered before one columnar send
MESH_CELL = 0.005  # m: vertex clustering of the visual meshes (keeps a recording small)
FRUSTUM_DEPTH = 0.25  # m: image-plane distance of the camera frustums (seen at 0.9 m)
APP_ID = "ibvs_depth_robustness"
DESIRED, CURRENT_CLASS, TRAIL = 1, 2, 3
TRAIL_COLOUR = (240, 150, 220)


# --- robot meshes ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """An indexed triangle mesh: vertices (m, 3) m, triangles (t, 3), smooth normals (m, 3)
    and one colour per vertex (m, 3) uint8."""

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    colours: np.ndarray


@dataclass(frozen=True, eq=False)
class MeshPart:
    """One visual part of the robot rigidly attached to ``link`` at ``T_link_part``: a mesh,
    or a box of ``half_size`` (m) and ``colour``."""

    entity: str
    link: str
    T_link_part: np.ndarray
    mesh: TriangleMesh | None = None
    half_size: tuple[float, float, float] | None = None
    colour: tuple[int, int, int] = (60, 60, 60)


_NS = {"c": "http://www.collada.org/2005/11/COLLADASchema"}


def _floats(el) -> np.ndarray:
    return np.array(el.text.split(), dtype=float)


def _dae_colours(root) -> dict[str, np.ndarray]:
    """material id → diffuse RGBA (0…1) of a COLLADA file."""
    effects = {}
    for eff in root.iterfind(".//c:library_effects/c:effect", _NS):
        col = eff.find(".//c:diffuse/c:color", _NS)
        effects[eff.get("id")] = None if col is None else _floats(col)
    out = {}
    for mat in root.iterfind(".//c:library_materials/c:material", _NS):
        ie = mat.find("c:instance_effect", _NS)
        out[mat.get("id")] = None if ie is None else effects.get(ie.get("url", "").lstrip("#"))
    return out


@cache
def load_collada(path: Path, cell: float = MESH_CELL) -> TriangleMesh:
    """The triangles of a COLLADA (.dae) file with its node transforms and diffuse colours.

    Rerun's Asset3D reads glTF/GLB, OBJ, STL and PLY, not COLLADA, so the visual meshes of
    example-robot-data are read here (triangles only) and logged as Mesh3D. Vertices closer
    than ``cell`` are merged (the recording stays small; the shape moves < cell)."""
    root = ET.parse(path).getroot()
    colours = _dae_colours(root)
    geoms = {g.get("id"): g for g in root.iterfind(".//c:library_geometries/c:geometry", _NS)}
    P, tris, C, n0 = [], [], [], 0
    for node in root.iterfind(".//c:visual_scene//c:node", _NS):
        m = node.find("c:matrix", _NS)
        M = np.eye(4) if m is None else _floats(m).reshape(4, 4)
        for ig in node.iterfind("c:instance_geometry", _NS):
            bind = {
                im.get("symbol"): im.get("target", "").lstrip("#")
                for im in ig.iterfind(".//c:instance_material", _NS)
            }
            mesh = geoms[ig.get("url").lstrip("#")].find("c:mesh", _NS)
            src = {
                s.get("id"): s.find("c:float_array", _NS) for s in mesh.iterfind("c:source", _NS)
            }
            pos_id = mesh.find("c:vertices/c:input[@semantic='POSITION']", _NS).get("source")
            pos = _floats(src[pos_id.lstrip("#")]).reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
            for tri in mesh.iterfind("c:triangles", _NS):
                inputs = tri.findall("c:input", _NS)
                stride = max(int(i.get("offset", 0)) for i in inputs) + 1
                voff = next(
                    int(i.get("offset", 0)) for i in inputs if i.get("semantic") == "VERTEX"
                )
                idx = _floats(tri.find("c:p", _NS)).astype(int).reshape(-1, stride)[:, voff]
                used, inv = np.unique(idx, return_inverse=True)
                rgba = colours.get(bind.get(tri.get("material"), tri.get("material")))
                rgba = np.array([0.8, 0.8, 0.8, 1.0]) if rgba is None else rgba
                P.append(pos[used])
                tris.append(inv.reshape(-1, 3) + n0)
                C.append(np.tile(np.round(255 * np.clip(rgba[:3], 0, 1)), (len(used), 1)))
                n0 += len(used)
    if not P:
        raise ConfigurationError(f"{path}: no triangles in this COLLADA file")
    return _weld(np.vstack(P), np.vstack(tris), np.vstack(C).astype(np.uint8), cell)


def _weld(P: np.ndarray, T: np.ndarray, C: np.ndarray, cell: float) -> TriangleMesh:
    """Merge the vertices of one grid cell (mean position), drop degenerate and repeated
    triangles, and compute area-weighted vertex normals."""
    key = np.floor(P / cell).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    V = np.zeros((len(first), 3))
    np.add.at(V, inv, P)
    V /= np.bincount(inv, minlength=len(first))[:, None]
    J = inv[T]
    J = J[(J[:, 0] != J[:, 1]) & (J[:, 1] != J[:, 2]) & (J[:, 0] != J[:, 2])]
    _, keep = np.unique(np.sort(J, axis=1), axis=0, return_index=True)
    J = J[np.sort(keep)]
    used, J = np.unique(J, return_inverse=True)  # drop the vertices no triangle uses
    V, J, colours = V[used], J.reshape(-1, 3), C[first][used]
    face = np.cross(V[J[:, 1]] - V[J[:, 0]], V[J[:, 2]] - V[J[:, 0]])
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, J[:, c], face)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    N = N / np.where(norm > 0, norm, 1.0)
    return TriangleMesh(V.astype(np.float32), J.astype(np.uint32), N.astype(np.float32), colours)


def robot_mesh_parts(urdf_path: Path, package_dir: Path) -> tuple[MeshPart, ...]:
    """The URDF's visual meshes, each with its pose on its link as Pinocchio computes it:
    T_link_part = oMf[link]⁻¹ · oMg (``updateGeometryPlacements``; a geometry placement is
    relative to the parent *joint*, so composing it with the link frame would apply the
    link8 → hand offset twice). Same at every q: the part is rigid on its link."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path))
    geom = pin.buildGeomFromUrdf(
        model, str(urdf_path), pin.GeometryType.VISUAL, package_dirs=[str(package_dir)]
    )
    data, gdata = model.createData(), pin.GeometryData(geom)
    q = pin.neutral(model)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pin.updateGeometryPlacements(model, data, geom, gdata)
    parts = []
    for i, obj in enumerate(geom.geometryObjects):
        link = model.frames[obj.parentFrame].name
        T = np.asarray((data.oMf[obj.parentFrame].inverse() * gdata.oMg[i]).homogeneous)
        if obj.meshPath and obj.meshPath.lower().endswith(".dae"):
            mesh = load_collada(Path(obj.meshPath))
            parts.append(MeshPart(f"{link}/{obj.name}", link, T, mesh=mesh))
    return tuple(parts)


# --- the lab in 3-D (from the MuJoCo model) ----------------------------------------------------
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


def _log_shape(rec, path: str, s: Shape) -> None:
    """A shape as a Rerun primitive (its pose as the entity's transform)."""
    rec.log(path, _transform(s.T), static=True)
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


# --- Rerun's script conventions ----------------------------------------------------------------
@dataclass(frozen=True)
class RerunSinks:
    """Where a recording goes beside its ``.rrd`` in --out: another file (``save``), a running
    viewer (``connect``, at ``url``), a gRPC + web viewer served on 127.0.0.1 (``serve``)."""

    save: Path | None = None
    connect: bool = False
    url: str | None = None
    serve: bool = False

    def sinks(self, rrd_path: Path) -> list:
        out = [rr.FileSink(str(rrd_path))]
        if self.save is not None and Path(self.save).resolve() != Path(rrd_path).resolve():
            out.append(rr.FileSink(str(self.save)))
        if self.connect:
            out.append(rr.GrpcSink(self.url))
        if self.serve:
            out.append(rr.GrpcServerSink(bind_ip="127.0.0.1"))
        return out


def add_rerun_args(parser) -> None:
    """Rerun's own script options (``rr.script_add_args``: --save, --connect, --url, --serve,
    --stdout, --headless) on a scenario script's parser. Call it once, in the parser's
    builder; :func:`rerun_sinks` reads them."""
    rr.script_add_args(parser)


def rerun_sinks(args) -> RerunSinks:
    """The :class:`RerunSinks` of parsed arguments (absent options: the default .rrd only).
    ``--stdout`` is refused: the scripts print their results on stdout."""
    if getattr(args, "stdout", False):
        raise ConfigurationError("--stdout is not supported (results go to stdout); use --save")
    save = getattr(args, "save", None)
    if save is not None and Path(save).suffix != ".rrd":
        raise ConfigurationError(f"--save must name a .rrd file, got {save}")
    return RerunSinks(
        save=None if save is None else Path(save),
        connect=bool(getattr(args, "connect", False)),
        url=getattr(args, "url", None),
        serve=bool(getattr(args, "serve", False)),
    )


def teardown(args) -> None:
    """``rr.script_teardown``: with --serve, open the web viewer and keep serving until Ctrl-C."""
    if getattr(args, "serve", False):
        rr.serve_web_viewer(open_browser=False, connect_to="rerun+http://127.0.0.1:9876/proxy")
        print("serving the recordings at rerun+http://127.0.0.1:9876/proxy (Ctrl-C ends)")
    rr.script_teardown(args)


# --- what one step hands over --------------------------------------------------------------------
@dataclass(frozen=True)
class StepLog:
    """What one control step hands to the recorder (arrays are copied by the caller)."""

    iteration: int
    time: float
    pixels: np.ndarray  # (n, 2) current points in pixels; rows of unseen points are ignored
    seen: np.ndarray  # (n,) bool
    feature_error_px: np.ndarray  # (n,) ‖s_i − s_i*‖ in pixels
    twist: np.ndarray  # (6,) camera twist (ν m/s, ω rad/s), optical frame
    qdot: np.ndarray  # (m,) commanded joint velocities (rad/s); m = 0 for the free camera
    pose_translation: np.ndarray  # (3,) m, pose of the camera in the desired camera frame
    pose_rotation: np.ndarray  # (3,) θu rad
    T_world_cam: np.ndarray  # (4, 4) optical frame
    link_poses: dict[str, np.ndarray] | None = None  # link name → T_world_link
    image: np.ndarray | None = None  # (H, W, 3) uint8 RGB
    #: what happened at this frame: injected sensor faults (Measurement.events), a saturated rig
    events: tuple[str, ...] = ()


def _quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Rotation matrix → quaternion (x, y, z, w)."""
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(x, R[2, 1] - R[1, 2])
    y = np.copysign(y, R[0, 2] - R[2, 0])
    z = np.copysign(z, R[1, 0] - R[0, 1])
    return np.array([x, y, z, w])


def _transform(T: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=T[:3, 3], quaternion=_quat_xyzw(T[:3, :3]))


def eigen_range(eigenvalues) -> tuple[float, float]:
    """The y range of the eigenvalue plot: symmetric about 0, 1.6 × the |Re λ| nearest 0 (the
    eigenvalue that decides stability stays in view, well clear of the zero line)."""
    re = np.abs(np.real(np.asarray(eigenvalues)))
    r = 1.6 * float(re.min()) if re.size else 1.0
    return -max(r, 1e-3), max(r, 1e-3)


def eigen_colours(eigenvalues) -> list[tuple[int, int, int]]:
    """Red for Re λ > 0 (unstable), shades of blue for the others."""
    blues = [(31, 119, 180), (70, 140, 200), (110, 160, 215), (60, 90, 160), (90, 120, 190)]
    return [
        fg.rgb(fg.UNSTABLE) if float(np.real(lam)) > 0 else blues[k % len(blues)]
        for k, lam in enumerate(np.asarray(eigenvalues).ravel())
    ]


# --- the one default layout ---------------------------------------------------------------------
def _series_view(
    name: str, origin: str, legend: bool = False, axis=None, visible=None
) -> rrb.TimeSeriesView:
    """A plot of ``origin``; ``visible``: which series of that entity it shows (default all)."""
    overrides = None
    if visible is not None:
        overrides = {origin: rr.SeriesLines.from_fields(visible_series=list(visible))}
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        contents="$origin" if visible is not None else "$origin/**",
        plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop, visible=legend),
        axis_y=None if axis is None else rrb.ScalarAxis(range=axis, zoom_lock=False),
        overrides=overrides,
    )


def _event_columns() -> rrb.TextLogColumns:
    """step, level and text (no entity path: every event is under ``events``)."""
    from rerun.blueprint.encodings import TextLogColumn, TextLogColumnKind, TimelineColumn

    return rrb.TextLogColumns(
        timeline_columns=[TimelineColumn("step"), TimelineColumn("sim_time", visible=False)],
        text_log_columns=[
            TextLogColumn(TextLogColumnKind.EntityPath, visible=False),
            TextLogColumn(TextLogColumnKind.LogLevel),
            TextLogColumn(TextLogColumnKind.Body),
        ],
    )


def _eye(world: str) -> rrb.EyeControls3D:
    if world == "panda":  # from the front left, the arm and the target both in view
        return rrb.EyeControls3D(
            position=(0.35, -1.55, 1.05), look_target=(0.6, 0.0, 0.3), eye_up=(0.0, 0.0, 1.0)
        )
    # free camera: the world is the desired camera frame (x right, y down, z forward)
    return rrb.EyeControls3D(
        position=(-0.75, -0.6, -0.35), look_target=(0.0, 0.0, 0.5), eye_up=(0.0, -1.0, 0.0)
    )


def blueprint(world: str = "panda", eigenvalues=None) -> rrb.Blueprint:
    """The one default layout of both worlds: wrist image | 3-D scene | summary and events on
    top, a grid of plots below; side panels collapsed, legends off where the view's name
    explains the colours (x y z: blue orange purple, as in the figures)."""
    plots = [
        _series_view("log10 ‖s − s*‖ (px): total dark, points thin", "plots/feature_error_log10"),
        _series_view(
            "Re eig(Q) at s*, zoomed on 0 (red > 0: unstable)",
            "plots/prediction",
            axis=None if eigenvalues is None else eigen_range(eigenvalues),
        ),
        _series_view("camera position error t (mm)", "plots/pose_error/translation", True),
        _series_view("camera rotation error θu (deg)", "plots/pose_error/rotation", True),
        _series_view(
            "camera twist ν (mm/s): x y z blue orange purple",
            "plots/twist",
            visible=[True] * 3 + [False] * 3,
        ),
        _series_view(
            "camera twist ω (deg/s): x y z blue orange purple",
            "plots/twist",
            visible=[False] * 3 + [True] * 3,
        ),
        _series_view("‖s − s*‖ (px), linear", "plots/feature_error"),
    ]
    if world == "panda":
        plots.insert(6, _series_view("joint velocities q̇1…q̇7 (deg/s)", "plots/joint_velocity"))
    scene = "3-D: camera (magenta), desired camera (green ghost)"
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(
                    name="wrist camera: s* green (1…n), s magenta, trails",
                    origin="world/camera/image",
                ),
                rrb.Spatial3DView(name=scene, origin="world", eye_controls=_eye(world)),
                rrb.Vertical(
                    rrb.TextDocumentView(name="prediction → outcome", origin="summary"),
                    rrb.TextLogView(name="events", origin="events", columns=_event_columns()),
                    row_shares=[3, 2],
                ),
                column_shares=[3, 4, 4],
            ),
            rrb.Grid(*plots, grid_columns=4),
            row_shares=[5, 4],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="step"),
        collapse_panels=True,
    )


# --- the recorder -----------------------------------------------------------------------------
def _new_buffer() -> dict[str, list]:
    from collections import defaultdict

    return defaultdict(list)


@dataclass(frozen=True)
class RecorderSetup:
    """What a recording fixes before the first step: intrinsics K (3×3), image W×H, the taught
    s* (n, 2) px, the target points in the world (n, 3), the desired optical frame, the world
    ("panda" or "free_camera"), the Panda's joint names, meshes and scene shapes, the predicted
    eigenvalues of Q and the opening summary (Markdown)."""

    K: np.ndarray
    width: int
    height: int
    s_star_pixels: np.ndarray
    target_points_world: np.ndarray
    T_world_cam_star: np.ndarray
    world: str = "panda"
    joint_names: tuple[str, ...] = ()
    mesh_parts: tuple[MeshPart, ...] = ()
    shapes: tuple[Shape, ...] = ()
    eigenvalues: np.ndarray | None = None
    summary_text: str = ""
    prediction_text: str = ""
    target_plate: tuple[np.ndarray, tuple[float, float]] | None = None


class RunRecorder:
    """Writes one run to ``path`` (.rrd) and the ``sinks``. A context manager; see the module
    docstring."""

    def __init__(
        self,
        path: Path,
        setup: RecorderSetup,
        *,
        recording_name: str | None = None,
        threaded: bool = True,
        image_every: int = 2,
        jpeg_quality: int = 75,
        sinks: RerunSinks = RerunSinks(),
        app_id: str = APP_ID,
    ) -> None:
        path = Path(path)
        if path.suffix != ".rrd":
            raise ConfigurationError(f"a recording path must end in .rrd, got {path}")
        if image_every < 1:
            raise ConfigurationError(f"image_every must be ≥ 1, got {image_every}")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.setup = path, setup
        self._n = len(setup.s_star_pixels)
        self._jpeg = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        self._links = sorted({p.link for p in setup.mesh_parts} | _shape_links(setup.shapes))
        eig = setup.eigenvalues
        self._eig = None if eig is None else np.real(np.asarray(eig)).astype(float).ravel()
        self._trail: list[np.ndarray] = []
        self._norms: list[float] = []
        self._tnorms: list[float] = []
        self._last_step = 0
        self._buf = _new_buffer()
        self._image_every = int(image_every)
        self._rec = rr.RecordingStream(app_id)
        self._rec.set_sinks(
            *sinks.sinks(path), default_blueprint=blueprint(setup.world, setup.eigenvalues)
        )
        self._rec.send_recording_name(recording_name or path.stem)
        self._log_static()
        self._log_opening()
        self._queue: queue.Queue[StepLog | None] = queue.Queue(maxsize=64)
        self._error: BaseException | None = None
        self._worker = None
        if threaded:
            self._worker = threading.Thread(target=self._work, name="rerun-recorder", daemon=True)
            self._worker.start()
        self._closed = False

    # -- static content ------------------------------------------------------------------
    def _pinhole(self, colour: str) -> rr.Pinhole:
        s = self.setup
        return rr.Pinhole(
            image_from_camera=np.asarray(s.K, float),
            width=s.width,
            height=s.height,
            camera_xyz=rr.ViewCoordinates.RDF,
            image_plane_distance=FRUSTUM_DEPTH,
            color=fg.rgb(colour),
            line_width=0.003 if colour == fg.CURRENT else 0.002,  # m, scene units
        )

    def _log_static(self) -> None:
        rec, s = self._rec, self.setup
        up = rr.ViewCoordinates.RIGHT_HAND_Z_UP if s.world == "panda" else rr.ViewCoordinates.RDF
        rec.log("world", up, static=True)
        rec.log("world/camera/image", self._pinhole(fg.CURRENT), static=True)
        classes = [
            rr.AnnotationInfo(id=DESIRED, label="desired s*", color=fg.rgb(fg.STABLE)),
            rr.AnnotationInfo(id=CURRENT_CLASS, label="current s", color=fg.rgb(fg.CURRENT)),
            rr.AnnotationInfo(id=TRAIL, label="trail of s", color=TRAIL_COLOUR),
        ]
        rec.log("world/camera/image", rr.AnnotationContext(classes), static=True)
        rec.log("world/desired_camera", _transform(np.asarray(s.T_world_cam_star)), static=True)
        rec.log("world/desired_camera/frustum", self._pinhole(fg.STABLE), static=True)
        labels = [str(i + 1) for i in range(self._n)]
        rec.log(
            "world/camera/image/desired",
            rr.Points2D(s.s_star_pixels, radii=6.0, class_ids=DESIRED, labels=labels),
            static=True,
        )
        rec.log(
            "world/target_points",
            rr.Points3D(
                s.target_points_world,
                radii=0.006 if s.world == "panda" else 0.012,
                colors=fg.rgb(fg.NEUTRAL) if s.world == "panda" else (235, 235, 235),
            ),
            static=True,
        )
        self._log_series_styles()
        for part in s.mesh_parts:
            _log_part(rec, f"world/robot/{part.entity}", part)
        for shape in s.shapes:
            base = "world/scene" if shape.link is None else f"world/robot/{shape.link}"
            _log_shape(rec, f"{base}/{shape.entity}", shape)
        if s.target_plate is not None:
            T_world_target, (sx, sy) = s.target_plate
            rec.log("world/target", _transform(np.asarray(T_world_target)), static=True)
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

    def _log_series_styles(self) -> None:
        rec, n = self._rec, self._n
        pts = [fg.rgb(fg.POINTS[i % len(fg.POINTS)]) for i in range(n)]
        xyz = [fg.rgb(c) for c in fg.XYZ]
        dark = fg.rgb(fg.NEUTRAL)
        styles = {
            "plots/feature_error_log10/norm": (["‖s − s*‖"], [dark], [3.0]),
            "plots/feature_error_log10/points": ([f"{i + 1}" for i in range(n)], pts, [1.0] * n),
            "plots/feature_error/norm": (["‖s − s*‖"], [dark], [3.0]),
            "plots/feature_error/points": ([f"{i + 1}" for i in range(n)], pts, [1.0] * n),
            "plots/twist": (["ν_x", "ν_y", "ν_z", "ω_x", "ω_y", "ω_z"], xyz + xyz, [1.5] * 6),
            "plots/pose_error/translation": (["t_x", "t_y", "t_z"], xyz, [1.5] * 3),
            "plots/pose_error/rotation": (["θu_x", "θu_y", "θu_z"], xyz, [1.5] * 3),
        }
        if self.setup.joint_names:
            m = len(self.setup.joint_names)
            names = [f"q̇{k + 1}" for k in range(m)]
            styles["plots/joint_velocity"] = (names, pts[:m] if m <= n else None, [1.5] * m)
        if self._eig is not None:
            names = [f"Re λ{k + 1} = {v:+.4f}" for k, v in enumerate(self._eig)] + ["0"]
            widths = [3.0 if v > 0 else 1.5 for v in self._eig] + [1.0]
            colours = [*eigen_colours(self._eig), (120, 120, 120)]
            styles["plots/prediction"] = (names, colours, widths)
        for ent, (names, colours, widths) in styles.items():
            rec.log(ent, rr.SeriesLines(names=names, colors=colours, widths=widths), static=True)

    def _log_opening(self) -> None:
        """Step 0: the prediction (summary and an event); the outcome comes at its step."""
        rec, s = self._rec, self.setup
        rec.set_time("step", sequence=0)
        self._summary(s.summary_text)
        if s.prediction_text:
            unstable = self._eig is not None and bool(np.any(self._eig > 0))
            rec.log("events", rr.TextLog(s.prediction_text, level="WARN" if unstable else "INFO"))

    def _summary(self, text: str) -> None:
        self._rec.log("summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    # -- per step ------------------------------------------------------------------------
    def log_step(self, step: StepLog) -> None:
        """Hand one step to the worker thread (blocks only if it falls 64 steps behind)."""
        if self._closed:
            raise ConfigurationError("log_step after close")
        if self._error is not None:
            raise self._error
        if self._worker is None:
            self._write(step)
        else:
            self._queue.put(step)

    def _work(self) -> None:
        while True:
            step = self._queue.get()
            if step is None:
                return
            try:
                self._write(step)
            except BaseException as exc:  # surfaced to the caller at the next log_step/close
                self._error = exc

    def _write(self, st: StepLog) -> None:
        rec = self._rec
        rec.set_time("step", sequence=st.iteration)
        rec.set_time("sim_time", duration=st.time)
        self._last_step = st.iteration
        if st.image is not None and st.iteration % self._image_every == 0:
            ok, buf = cv2.imencode(".jpg", cv2.cvtColor(st.image, cv2.COLOR_RGB2BGR), self._jpeg)
            if ok:
                rec.log(
                    "world/camera/image/rgb",
                    rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg"),
                )
        seen = np.asarray(st.seen, bool)
        pts = np.asarray(st.pixels, float)
        rec.log(
            "world/camera/image/current",
            rr.Points2D(pts[seen], radii=4.0, class_ids=CURRENT_CLASS, show_labels=False),
        )
        self._trail.append(np.where(seen[:, None], pts, np.nan))
        if st.iteration % TRAIL_EVERY == 0:
            self._log_trails()
        if st.events:  # a fault as it happens: an event at its step (lost points are not drawn)
            rec.log("events", rr.TextLog("fault: " + "; ".join(st.events), level="WARN"))
        self._buffer(st)
        if len(self._buf["step"]) >= FLUSH_EVERY:
            self._send_columns()

    def _buffer(self, st: StepLog) -> None:
        """Numeric series and poses, sent as columns (one call per entity), in mm and deg."""
        err = np.asarray(st.feature_error_px, float)
        norm = float(np.sqrt(np.nansum(err**2)))
        self._norms.append(norm)
        self._tnorms.append(float(np.linalg.norm(st.pose_translation)))
        b = self._buf
        b["step"].append(st.iteration)
        b["time"].append(st.time)
        b["plots/feature_error/norm"].append([norm])
        b["plots/feature_error/points"].append(err)
        with np.errstate(divide="ignore"):
            b["plots/feature_error_log10/norm"].append([np.log10(max(norm, 1e-12))])
            b["plots/feature_error_log10/points"].append(np.log10(np.maximum(err, 1e-12)))
        tw = np.asarray(st.twist, float)
        b["plots/twist"].append(np.concatenate([1e3 * tw[:3], np.degrees(tw[3:])]))
        if self.setup.joint_names:
            b["plots/joint_velocity"].append(np.degrees(np.asarray(st.qdot, float)))
        b["plots/pose_error/translation"].append(1e3 * np.asarray(st.pose_translation, float))
        b["plots/pose_error/rotation"].append(np.degrees(np.asarray(st.pose_rotation, float)))
        if self._eig is not None:
            b["plots/prediction"].append(np.append(self._eig, 0.0))
        b["T:world/camera"].append(st.T_world_cam)
        if st.link_poses:
            for link in self._links:
                T = st.link_poses.get(link)
                b[f"T:world/robot/{link}"].append(np.eye(4) if T is None else T)

    def _log_trails(self) -> None:
        hist = np.asarray(self._trail)  # (k, n, 2)
        k = min(len(hist), TRAIL_VERTICES)
        idx = np.unique(np.linspace(0, len(hist) - 1, k).astype(int))
        strips = [t[np.all(np.isfinite(t), axis=1)] for t in np.swapaxes(hist[idx], 0, 1)]
        self._rec.log(
            "world/camera/image/trails",
            rr.LineStrips2D(strips, radii=1.0, class_ids=TRAIL, show_labels=False),
        )

    def _send_columns(self) -> None:
        b = self._buf
        if not b["step"]:
            return
        indexes = [
            rr.TimeColumn("step", sequence=np.asarray(b["step"])),
            rr.TimeColumn("sim_time", duration=np.asarray(b["time"])),
        ]
        for key, rows in b.items():
            if key in ("step", "time") or not rows:
                continue
            if key.startswith("T:"):
                T = np.asarray(rows)
                quats = np.array([_quat_xyzw(R) for R in T[:, :3, :3]])
                cols = rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quats)
                self._rec.send_columns(key[2:], indexes=indexes, columns=cols)
            else:
                vals = np.asarray(rows, float)
                cols = rr.Scalars.columns(scalars=vals).partition([vals.shape[1]] * len(vals))
                self._rec.send_columns(key, indexes=indexes, columns=cols)
        self._buf = _new_buffer()

    # -- closing ---------------------------------------------------------------------------
    def close(self, summary_text: str | None = None, outcome: RunEnd | None = None) -> None:
        """Drain the queue, log the events known only at the end at their own steps (closest
        approach, left the goal, the outcome) and the final summary at the outcome's step,
        then flush the file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._worker is not None:
            self._queue.put(None)
            self._worker.join()
        if self._error is None:
            self._send_columns()
            if self._trail:
                self._log_trails()
            end = self._last_step if outcome is None or outcome.step is None else outcome.step
            for ev in run_events(self._norms, self._tnorms, outcome):
                self._rec.set_time("step", sequence=ev.step)
                self._rec.log("events", rr.TextLog(ev.text, level=ev.level))
            if summary_text is not None:
                self._rec.set_time("step", sequence=end)
                self._summary(summary_text)
        self._rec.flush()
        self._rec.disconnect()
        if self._error is not None:
            raise self._error

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class RunEnd:
    """How a run ended, for the recording: the outcome, its step (None: undecided), why."""

    outcome: Outcome | None
    step: int | None
    reason: str = ""


@dataclass(frozen=True)
class Event:
    """One line of the events log: at ``step``, a Rerun TextLog level, the text."""

    step: int
    level: str
    text: str


_GOOD = (Outcome.CONVERGED,)


def run_events(norms, translation_norms, end: RunEnd | None = None) -> list[Event]:
    """The events of a run from its series (index = step): the closest approach (min ‖s − s*‖),
    leaving the goal (controllers.outcome.departure_iteration: ‖t‖ > 10 × its start, after
    the closest approach) and the outcome at its step."""
    e = np.asarray(norms, float)
    t = np.asarray(translation_norms, float)
    out = []
    if e.size and np.isfinite(e).any():
        k = int(np.nanargmin(e))
        out.append(
            Event(
                k,
                "INFO",
                f"closest approach: ‖s − s*‖ = {e[k]:.3g} px at step {k} "
                f"(‖t‖ = {1e3 * t[k]:.3g} mm)",
            )
        )
        d = departure_iteration(t) if t.size else None
        if d is not None and d > k:
            out.append(
                Event(
                    d,
                    "WARN",
                    f"left the goal at step {d}: ‖t‖ = {1e3 * t[d]:.3g} mm > "
                    f"{DEPARTURE_FACTOR:g} × its start ({1e3 * t[0]:.3g} mm)",
                )
            )
    if end is not None and end.outcome is not None:
        step = len(e) - 1 if end.step is None else int(end.step)
        level = "INFO" if end.outcome in _GOOD else "ERROR"
        out.append(Event(step, level, f"outcome: {end.outcome.value} at step {step}: {end.reason}"))
    return sorted(out, key=lambda ev: ev.step)


def _shape_links(shapes) -> set[str]:
    return {s.link for s in shapes if s.link is not None}


def _log_part(rec, ent: str, part: MeshPart) -> None:
    rec.log(ent, _transform(part.T_link_part), static=True)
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


def prediction_line(prediction) -> str:
    """One line: the analysis' verdict at s* (for the events log at step 0)."""
    if prediction.stable:
        return f"prediction: STABLE (max Re λ = {prediction.max_real:+.4f} < 0)"
    return (
        f"prediction: UNSTABLE ({prediction.n_unstable} eigenvalue(s) of Q > 0, "
        f"max Re λ = {prediction.max_real:+.4f})"
    )


def recorder_setup(
    setup, size, points, text: str, plate=None, mesh_parts=(), shapes=(), joints=()
) -> RecorderSetup:
    """The :class:`RecorderSetup` of a servo run (``setup``: controllers.servo.ServoSetup):
    image ``size`` (W, H), target ``points`` in the world (n, 3), the opening Markdown, the
    target's (T_world_target, plate size) and the Panda's parts (none: the free camera)."""
    panda = bool(mesh_parts)
    return RecorderSetup(
        K=np.asarray(setup.K.K),
        width=int(size[0]),
        height=int(size[1]),
        s_star_pixels=np.asarray(setup.p_star),
        target_points_world=np.asarray(points, float),
        T_world_cam_star=np.asarray(setup.T_world_cam_star),
        world="panda" if panda else "free_camera",
        joint_names=tuple(joints),
        mesh_parts=tuple(mesh_parts),
        shapes=tuple(shapes),
        eigenvalues=np.asarray(setup.prediction.eigenvalues),
        summary_text=text,
        prediction_text=prediction_line(setup.prediction),
        target_plate=plate,
    )


def run_end(result) -> RunEnd:
    return RunEnd(result.outcome, result.outcome_iteration, result.reason)


# --- the recorder as an observer of the servo loop ---------------------------------------------
class RecorderObserver:
    """Hands every step of the loop (controllers.servo) to a :class:`RunRecorder`, made when the
    run starts (it needs the setup: s*, K, the prediction) and closed at the end with the
    observation beside the prediction (``summary(setup, result)``: Markdown) and the events."""

    def __init__(self, make_recorder, summary, link_poses=None) -> None:
        self._make = make_recorder
        self._summary = summary
        self._link_poses = link_poses
        self._recorder = None
        self._setup = None

    def start(self, setup) -> None:
        self._setup = setup
        self._recorder = self._make(setup, self._summary(setup, None))

    def step(self, rec) -> None:
        from controllers.lie import so3_log

        f = rec.frame
        act = None if rec.rig is None else rec.rig.actuation
        n_joints = 0 if f.q is None else len(f.q)
        self._recorder.log_step(
            StepLog(
                iteration=rec.iteration,
                time=f.time,
                pixels=rec.measurement.pixels,
                seen=rec.measurement.seen,
                feature_error_px=rec.feature_error_px,
                twist=rec.twist,
                qdot=np.zeros(n_joints) if act is None else act,
                pose_translation=rec.translation_error,
                pose_rotation=so3_log(rec.R_error),
                T_world_cam=f.T_world_cam,
                link_poses=None
                if self._link_poses is None or f.q is None
                else self._link_poses(f.q),
                image=f.image,
                events=_step_events(rec),
            )
        )

    def end(self, result) -> None:
        if self._recorder is not None:
            self._recorder.close(self._summary(self._setup, result), run_end(result))


def panda_visuals(rig):
    """The Panda's visual meshes, the lab's shapes, the link-pose function and the joint
    names, for recording a run of the PandaRig ``rig``."""
    from sim.robot_description import ARM_JOINT_NAMES, panda_urdf_path, share_dir

    parts = robot_mesh_parts(panda_urdf_path(), share_dir())
    shapes = scene_shapes(rig.world.model)
    links = tuple(sorted({p.link for p in parts} | _shape_links(shapes)))
    kin = rig.kinematics

    def link_poses(q):
        return kin.link_poses(q, links)

    return parts, shapes, link_poses, ARM_JOINT_NAMES


def _step_events(rec) -> tuple[str, ...]:
    """The faults of a step: what the sensor's fault injectors did at this frame."""
    return tuple(rec.measurement.events)


def recorder_observer(
    scn, rig, rrd_path: Path, image_every: int, threaded: bool, summary, sinks=RerunSinks()
):
    """The recorder of a scenario's run: the robot's meshes, the lab and the link poses for the
    Panda, none for the free camera; ``summary(setup, result)`` gives the Markdown text;
    ``sinks``: where else it streams (:func:`rerun_sinks` of the command line)."""
    parts, shapes, link_poses, joints = (), (), None, ()
    if scn.world == "panda":
        parts, shapes, link_poses, joints = panda_visuals(rig)

    def make(setup, text: str) -> RunRecorder:
        return RunRecorder(
            rrd_path,
            recorder_setup(
                setup,
                (scn.camera.width, scn.camera.height),
                scn.target.points_in(scn.T_world_target),
                text,
                (scn.T_world_target, scn.target.plate_size) if parts else None,
                parts,
                shapes,
                joints,
            ),
            recording_name=scn.name,
            threaded=threaded,
            image_every=image_every,
            sinks=sinks,
        )

    return RecorderObserver(make, summary, link_poses)


# --- a finished run (the free camera's paper figures) -------------------------------------------
def record_result(
    result,
    path: Path,
    name: str,
    size: tuple[int, int],
    points_world: np.ndarray,
    text: str = "",
    sinks: RerunSinks = RerunSinks(),
) -> Path:
    """Write a finished run (controllers.servo.ServoResult of a rig without a robot) through
    the same recorder and layout as a live run: its trace replayed step by step (the camera
    pose from the pose error, the per-point error from the exact projection), then the events
    and the outcome at their steps."""
    from controllers.camera import project_to_pixels
    from controllers.lie import transform_points

    setup, tr = result.setup, result.trace
    X = np.asarray(points_world, float)
    rs = recorder_setup(setup, size, X, text or _markdown(name, result, None))
    with RunRecorder(path, rs, recording_name=name, threaded=False, sinks=sinks) as rec:
        for k in range(tr.iterations):
            T = offset_pose(setup.T_world_cam_star, tr.translation_error[k], tr.rotation_error[k])
            exact, _ = project_to_pixels(transform_points(invert(T), X), setup.K.K)
            px = np.asarray(tr.pixels[k])
            rec.log_step(
                StepLog(
                    iteration=k,
                    time=float(tr.time[k]),
                    pixels=np.nan_to_num(px),
                    seen=np.all(np.isfinite(px), axis=1),
                    feature_error_px=np.linalg.norm(exact - setup.p_star_exact, axis=1),
                    twist=tr.twist[k],
                    qdot=np.zeros(0),
                    pose_translation=tr.translation_error[k],
                    pose_rotation=tr.rotation_error[k],
                    T_world_cam=T,
                )
            )
        rec.close(_markdown(name, result, result), run_end(result))
    return Path(path)


def _markdown(name: str, result, final) -> str:
    """The summary of a bare run: the prediction, and the outcome once ``final`` is given."""
    p = result.prediction
    lines = [f"# {name}", ""]
    if final is not None:
        lines += [
            "## Observation",
            "",
            f"- outcome: **{final.outcome.value}** at iteration {final.outcome_iteration}",
            f"- {final.reason}",
            f"- prediction ({'stable' if p.stable else 'UNSTABLE'}) vs observation: "
            f"**{ {True: 'agrees', False: 'DISAGREES', None: 'n/a'}[final.prediction_agrees] }**",
            "",
        ]
    return "\n".join([*lines, "## Prediction (analysis at s = s*)", "", "```", p.summary(), "```"])


# --- reading a recording back (tests, screenshots) ------------------------------------------------
def entity_paths(path: Path) -> set[str]:
    """The entity paths stored in an .rrd file, read back with Rerun's own reader."""
    paths: set[str] = set()
    reader = rr.chunk.RrdReader(str(path))
    for chunk in reader.stream():
        paths.add(str(chunk.entity_path))
    return paths


def read_component(path: Path, entity: str, column: str) -> list[tuple[int | None, object]]:
    """(step, value) rows of one component column (e.g. ``"TextLog:text"``) of an entity in
    an .rrd file, by step (static rows, step None, first; ties in file order: the chunks come
    back in the order the stream flushed them, not by step)."""
    rows = []
    for chunk in rr.chunk.RrdReader(str(path)).stream():
        if str(chunk.entity_path) != entity:
            continue
        b = chunk.to_record_batch()
        if column not in b.schema.names:
            continue
        vals = b.column(column).to_pylist()
        steps = b.column("step").to_pylist() if "step" in b.schema.names else [None] * len(vals)
        rows += list(zip(steps, vals))
    return sorted(rows, key=lambda r: -1 if r[0] is None else r[0])
