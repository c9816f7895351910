"""Rerun recording of a closed-loop run (one ``.rrd`` per run, one default blueprint).

Entity paths (hierarchical, as in Rerun's own examples):

    world/robot/<link>/<part>        URDF collision meshes, posed each step (Transform3D per link)
    world/target/plate               the target's plate (static, in the target frame)
    world/target_points              the target's feature points in the world (static)
    world/camera                     T_world_cam, the optical frame (x right, y down, z forward)
    world/camera/image               Pinhole (K, RDF) + the wrist image (JPEG)
    world/camera/image/desired       s* (pixels, static)
    world/camera/image/current       s(t) (pixels)
    world/camera/image/trails        past s(t), one polyline per point
    plots/feature_error/norm         ‖s − s*‖ (px); plots/feature_error/points: one per point
    plots/twist                      camera twist (ν, ω), optical frame (6 series)
    plots/joint_velocity             q̇ (rad/s), one series per joint
    plots/pose_error/translation     (mm); plots/pose_error/rotation: θu (deg)
    plots/prediction                 Re eig(Q), six constant lines for reference
    summary                          prediction and outcome (Markdown)

Timelines: ``step`` (iteration) and ``sim_time`` (simulated seconds). The wrist image is
logged every ``image_every`` steps (JPEG, default every 2nd: a 600-step run stays a few MB);
everything else every step. Logging runs in a
worker thread so the control loop only hands over arrays; :meth:`RunRecorder.close` (also on
an exception or Ctrl-C, via the context manager) drains the queue and flushes the file.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from controllers.errors import ConfigurationError

TRAIL_EVERY = 5  # steps between trail updates
TRAIL_VERTICES = 120  # at most this many vertices per trail polyline
FLUSH_EVERY = 25  # steps of numeric series buffered before one columnar send
TWIST_NAMES = ("nu_x", "nu_y", "nu_z", "omega_x", "omega_y", "omega_z")


def _new_buffer() -> dict[str, list]:
    from collections import defaultdict

    return defaultdict(list)


@dataclass(frozen=True)
class MeshPart:
    """One visual part of the robot: a mesh file or a box, rigidly attached to ``link``."""

    entity: str
    link: str
    T_link_part: np.ndarray
    mesh_path: Path | None = None
    half_size: tuple[float, float, float] | None = None


def robot_mesh_parts(urdf_path: Path, package_dir: Path) -> tuple[MeshPart, ...]:
    """The URDF's collision geometry (STL meshes and boxes) with its placement on each link."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path))
    geom = pin.buildGeomFromUrdf(
        model, str(urdf_path), pin.GeometryType.COLLISION, package_dirs=[str(package_dir)]
    )
    parts = []
    for obj in geom.geometryObjects:
        link = model.frames[obj.parentFrame].name
        T = np.asarray(obj.placement.homogeneous)
        if obj.meshPath and obj.meshPath.lower().endswith(".stl"):
            parts.append(MeshPart(f"{link}/{obj.name}", link, T, mesh_path=Path(obj.meshPath)))
        elif hasattr(obj.geometry, "halfSide"):
            hs = tuple(float(h) for h in obj.geometry.halfSide)
            parts.append(MeshPart(f"{link}/{obj.name}", link, T, half_size=hs))
    return tuple(parts)


@dataclass(frozen=True)
class StepLog:
    """What one control step hands to the recorder (arrays are copied by the caller)."""

    iteration: int
    time: float
    pixels: np.ndarray  # (n, 2) current points in pixels; rows of unseen points are ignored
    seen: np.ndarray  # (n,) bool
    feature_error_px: np.ndarray  # (n,) ‖s_i − s_i*‖ in pixels
    twist: np.ndarray  # (6,) camera twist (ν, ω), optical frame
    qdot: np.ndarray  # (7,) commanded joint velocities
    pose_translation: np.ndarray  # (3,) m, pose of the camera in the desired camera frame
    pose_rotation: np.ndarray  # (3,) θu rad
    T_world_cam: np.ndarray  # (4, 4) optical frame
    link_poses: dict[str, np.ndarray] | None = None  # link name → T_world_link
    image: np.ndarray | None = None  # (H, W, 3) uint8 RGB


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


def blueprint() -> rrb.Blueprint:
    """The one default layout: wrist image | 3-D scene, and the time series below."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial2DView(name="Wrist camera", origin="world/camera/image"),
                rrb.Spatial3DView(name="Robot", origin="world"),
                rrb.TextDocumentView(name="Prediction vs outcome", origin="summary"),
                column_shares=[3, 3, 2],
            ),
            rrb.Grid(
                rrb.TimeSeriesView(
                    name="Feature error ‖s − s*‖ (px)", origin="plots/feature_error"
                ),
                rrb.TimeSeriesView(name="Camera twist (optical frame)", origin="plots/twist"),
                rrb.TimeSeriesView(name="Joint velocities (rad/s)", origin="plots/joint_velocity"),
                rrb.TimeSeriesView(
                    name="Camera translation error (mm)", origin="plots/pose_error/translation"
                ),
                rrb.TimeSeriesView(
                    name="Camera rotation error θu (deg)", origin="plots/pose_error/rotation"
                ),
                rrb.TimeSeriesView(name="Predicted Re eig(Q)", origin="plots/prediction"),
            ),
            row_shares=[3, 2],
        ),
        rrb.TimePanel(expanded=True),
        collapse_panels=False,
    )


class RunRecorder:
    """Writes one run to ``path`` (.rrd). Use as a context manager; see the module docstring."""

    def __init__(
        self,
        path: Path,
        *,
        app_id: str,
        K: np.ndarray,
        width: int,
        height: int,
        s_star_pixels: np.ndarray,
        target_points_world: np.ndarray,
        joint_names: tuple[str, ...],
        mesh_parts: tuple[MeshPart, ...] = (),
        eigenvalues: np.ndarray | None = None,
        summary_text: str = "",
        jpeg_quality: int = 75,
        recording_name: str | None = None,
        target_plate: tuple[np.ndarray, tuple[float, float]] | None = None,
        threaded: bool = True,
        image_every: int = 2,
    ) -> None:
        path = Path(path)
        if path.suffix != ".rrd":
            raise ConfigurationError(f"a recording path must end in .rrd, got {path}")
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._joint_names = tuple(joint_names)
        self._n = len(s_star_pixels)
        self._jpeg = [int(cv2.IMWRITE_JPEG_QUALITY), int(jpeg_quality)]
        self.mesh_parts = tuple(mesh_parts)
        self._links = sorted({p.link for p in mesh_parts})
        self._eig = None if eigenvalues is None else np.asarray(eigenvalues).real.copy()
        self._trail: list[np.ndarray] = []
        self._buf = _new_buffer()
        self._rec = rr.RecordingStream(app_id)
        self._rec.save(str(path), default_blueprint=blueprint())
        self._rec.send_recording_name(recording_name or path.stem)
        self._log_static(K, width, height, s_star_pixels, target_points_world, mesh_parts)
        if target_plate is not None:
            T_world_target, (sx, sy) = target_plate
            self._rec.log("world/target", _transform(np.asarray(T_world_target)), static=True)
            self._rec.log(
                "world/target/plate",
                rr.Boxes3D(
                    half_sizes=[[sx / 2, sy / 2, 0.002]],
                    centers=[[0.0, 0.0, -0.002]],
                    colors=[235, 235, 235],
                    fill_mode="solid",
                ),
                static=True,
            )
        self.set_summary(summary_text)
        self._queue: queue.Queue[StepLog | None] = queue.Queue(maxsize=64)
        self._error: BaseException | None = None
        if image_every < 1:
            raise ConfigurationError(f"image_every must be ≥ 1, got {image_every}")
        self._image_every = int(image_every)
        self._worker = None
        if threaded:
            self._worker = threading.Thread(target=self._work, name="rerun-recorder", daemon=True)
            self._worker.start()
        self._closed = False

    # -- static content ------------------------------------------------------------------
    def _log_static(self, K, width, height, s_star_pixels, target_points_world, mesh_parts):
        rec = self._rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "world/camera/image",
            rr.Pinhole(
                image_from_camera=np.asarray(K, float),
                width=width,
                height=height,
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.1,
            ),
            static=True,
        )
        labels = [str(i + 1) for i in range(self._n)]
        rec.log(
            "world/camera/image/desired",
            rr.Points2D(s_star_pixels, radii=5.0, colors=[0, 200, 0], labels=labels),
            static=True,
        )
        rec.log(
            "world/target_points",
            rr.Points3D(target_points_world, radii=0.006, colors=[230, 30, 30], labels=labels),
            static=True,
        )
        series = {
            "plots/feature_error/points": [f"point {i + 1}" for i in range(self._n)],
            "plots/twist": list(TWIST_NAMES),
            "plots/joint_velocity": list(self._joint_names),
            "plots/pose_error/translation": ["t_x", "t_y", "t_z"],
            "plots/pose_error/rotation": ["θu_x", "θu_y", "θu_z"],
            "plots/prediction": [f"Re λ{k + 1}" for k in range(6)],
            "plots/feature_error/norm": ["‖s − s*‖"],
        }
        for ent, names in series.items():
            rec.log(ent, rr.SeriesLines(names=names), static=True)
        for part in mesh_parts:
            ent = f"world/robot/{part.entity}"
            rec.log(ent, _transform(part.T_link_part), static=True)
            if part.mesh_path is not None:
                rec.log(
                    ent, rr.Asset3D(path=part.mesh_path, albedo_factor=[200, 200, 210]), static=True
                )
            elif part.half_size is not None:
                rec.log(
                    ent,
                    rr.Boxes3D(half_sizes=[part.half_size], colors=[60, 60, 60], fill_mode="solid"),
                    static=True,
                )

    def set_summary(self, text: str) -> None:
        """Replace the Markdown summary (prediction, later prediction vs outcome)."""
        self._rec.log(
            "summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True
        )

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
            rr.Points2D(
                pts[seen],
                radii=4.0,
                colors=[255, 60, 60],
                labels=[str(i + 1) for i in np.flatnonzero(seen)],
            ),
        )
        self._trail.append(np.where(seen[:, None], pts, np.nan))
        if st.iteration % TRAIL_EVERY == 0:
            self._log_trails()
        # numeric series and poses: buffered, sent as columns (one call per entity)
        err = np.asarray(st.feature_error_px, float)
        b = self._buf
        b["step"].append(st.iteration)
        b["time"].append(st.time)
        b["plots/feature_error/norm"].append([float(np.sqrt(np.nansum(err**2)))])
        b["plots/feature_error/points"].append(err)
        b["plots/twist"].append(np.asarray(st.twist, float))
        b["plots/joint_velocity"].append(np.asarray(st.qdot, float))
        b["plots/pose_error/translation"].append(1e3 * np.asarray(st.pose_translation, float))
        b["plots/pose_error/rotation"].append(np.degrees(np.asarray(st.pose_rotation, float)))
        if self._eig is not None:
            b["plots/prediction"].append(self._eig)
        b["T:world/camera"].append(st.T_world_cam)
        if st.link_poses:
            for link in self._links:
                T = st.link_poses.get(link)
                b[f"T:world/robot/{link}"].append(np.eye(4) if T is None else T)
        if len(b["step"]) >= FLUSH_EVERY:
            self._send_columns()

    def _log_trails(self) -> None:
        hist = np.asarray(self._trail)  # (k, n, 2)
        k = min(len(hist), TRAIL_VERTICES)
        idx = np.unique(np.linspace(0, len(hist) - 1, k).astype(int))
        strips = [t[np.all(np.isfinite(t), axis=1)] for t in np.swapaxes(hist[idx], 0, 1)]
        self._rec.log(
            "world/camera/image/trails", rr.LineStrips2D(strips, radii=1.0, colors=[255, 160, 60])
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
    def close(self, summary_text: str | None = None) -> None:
        """Drain the queue, write the final summary and flush the file (idempotent)."""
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
        if summary_text is not None:
            self.set_summary(summary_text)
        self._rec.flush()
        self._rec.disconnect()
        if self._error is not None:
            raise self._error

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def entity_paths(path: Path) -> set[str]:
    """The entity paths stored in an .rrd file, read back with Rerun's own reader."""
    paths: set[str] = set()
    reader = rr.chunk.RrdReader(str(path))
    for chunk in reader.stream():
        paths.add(str(chunk.entity_path))
    return paths


# --- the recorder as an observer of the servo loop ---------------------------------------------
class RecorderObserver:
    """Hands every step of the loop (controllers.servo) to a :class:`RunRecorder`, made when the
    run starts (it needs the setup: s*, K, the prediction) and closed at the end with the
    observation beside the prediction (``summary(setup, result)``: Markdown)."""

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
            )
        )

    def end(self, result) -> None:
        if self._recorder is not None:
            self._recorder.close(self._summary(self._setup, result))


def recorder_observer(scn, rig, rrd_path: Path, image_every: int, threaded: bool, summary):
    """The recorder of a scenario's run: the robot's meshes and link poses for the Panda, none
    for the free camera; ``summary(setup, result)`` gives the Markdown text."""
    panda = scn.world == "panda"
    parts, link_poses, joints = (), None, ()
    if panda:
        from sim.robot_description import ARM_JOINT_NAMES, panda_urdf_path, share_dir

        parts = robot_mesh_parts(panda_urdf_path(), share_dir())
        links = tuple(sorted({p.link for p in parts}))
        kin, joints = rig.kinematics, ARM_JOINT_NAMES

        def link_poses(q):
            return kin.link_poses(q, links)

    def make(setup, text: str) -> RunRecorder:
        return RunRecorder(
            rrd_path,
            app_id="ibvs_depth_robustness",
            recording_name=scn.name,
            threaded=threaded,
            image_every=image_every,
            target_plate=(scn.T_world_target, scn.target.plate_size) if panda else None,
            K=setup.K.K,
            width=scn.camera.width,
            height=scn.camera.height,
            s_star_pixels=setup.p_star,
            target_points_world=scn.target.points_in(scn.T_world_target),
            joint_names=joints,
            mesh_parts=parts,
            eigenvalues=setup.prediction.eigenvalues,
            summary_text=text,
        )

    return RecorderObserver(make, summary, link_poses)
