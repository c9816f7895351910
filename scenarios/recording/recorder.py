"""The recorder: one run written to an .rrd file (and the sinks) in the one layout of
:mod:`.layout`, for both worlds (entity paths and timelines: the package's docstring). A step
hands over a :class:`StepLog`; a :class:`RecorderSetup` fixes what is known before the first.
The wrist image is logged every ``image_every`` steps (JPEG), the trails and the camera's path
every :data:`TRAIL_EVERY`, the rest every step, all by one :class:`~.sinks.Worker` in the order
handed over; :meth:`Recorder.close` (also on an exception or Ctrl-C, via the context manager)
drains it, logs the events only known at the end at their own steps and flushes the file, then
the other sinks (:mod:`.streams`: one stream per sink, every wait bounded, a failed sink a
RecordingError naming it).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import rerun as rr

from controllers.errors import ConfigurationError, RecordingError
from scenarios.core import palette as fg
from scenarios.recording.events import LEVELS, Ending, Event, as_step, run_events
from scenarios.recording.lab import Shape, log_scene, quat_xyzw, robot_links
from scenarios.recording.layout import (
    CURRENT_CLASS,
    DESIRED,
    ESTIMATION_CERTIFICATE,
    ESTIMATION_DEPTH,
    TRAIL,
    annotation_context,
    blueprint,
    certified_interval,
    series_styles,
)
from scenarios.recording.meshes import MeshPart
from scenarios.recording.sinks import RRD_ONLY, RerunSinks, Worker
from scenarios.recording.streams import Streams

TRAIL_EVERY = 5  # steps between updates of the image trails and the camera's path
TRAIL_VERTICES = 120  # at most this many vertices per trail polyline (and the camera's path)
FLUSH_EVERY = 25  # steps of numeric series buffered before one columnar send
APP_ID = "ibvs_depth_robustness"


@dataclass(frozen=True)
class StepLog:
    """What one control step hands to the recorder (arrays are copied by the caller), logged
    at step ``iteration`` of the ``step`` timeline and ``time`` (s) of ``sim_time``."""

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


@dataclass(frozen=True)
class RecorderSetup:
    """What a recording fixes before the first step: intrinsics K (3×3, px), image W×H px, the
    taught s* (n, 2) px, the target points in the world (n, 3) m, the desired optical frame,
    the world ("panda" or "free_camera"), the Panda's joint names, meshes and scene shapes,
    the predicted eigenvalues of Q, the opening summary (Markdown) and prediction line, the
    target's (T_world_target, plate size in m) and whether the run has an ``estimation``
    phase (its plots in the layout)."""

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
    estimation: bool = False


def _real(eigenvalues) -> np.ndarray | None:
    """The real parts of eigenvalues as a flat float array (None stays None)."""
    return None if eigenvalues is None else np.real(np.asarray(eigenvalues)).astype(float).ravel()


def _level(eig: np.ndarray | None) -> str:
    """The events level of a prediction: WARN if an eigenvalue's real part is > 0, else INFO."""
    return "WARN" if eig is not None and bool(np.any(eig > 0)) else "INFO"


class Recorder:
    """Writes one run to ``path`` (.rrd) and the ``sinks`` (module docstring); a context
    manager. ``image_every``: steps between wrist images; ``threaded``: log in a worker."""

    def __init__(
        self,
        path: Path,
        setup: RecorderSetup,
        *,
        recording_name: str | None = None,
        threaded: bool = True,
        image_every: int = 2,
        jpeg_quality: int = 75,
        sinks: RerunSinks = RRD_ONLY,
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
        self._links = robot_links(setup.mesh_parts, setup.shapes)
        self._eig = _real(setup.eigenvalues)
        self._trail: list[np.ndarray] = []
        self._path: list[np.ndarray] = []
        self._norms: list[float] = []
        self._tnorms: list[float] = []
        self._offset = 0  # the step at which the servo phase starts (begin_servo)
        self._last_step = 0
        self._buf: dict[str, list] = defaultdict(list)
        self._image_every = int(image_every)
        bp = blueprint(setup.world, setup.eigenvalues, setup.estimation)
        self._rec = Streams(app_id, sinks.targets(path), bp, recording_name or path.stem)
        self._log_static()
        self._log_opening()
        self._worker = Worker(threaded)
        self._closed = False

    # -- static content ------------------------------------------------------------------
    def _log_static(self) -> None:
        """The scene (:func:`.lab.log_scene`), the image's classes and s*, the series' styles."""
        rec, s = self._rec, self.setup
        log_scene(rec, s)
        rec.log("world/camera/image", annotation_context(), static=True)
        labels = [str(i + 1) for i in range(self._n)]
        rec.log(
            "world/camera/image/desired",
            rr.Points2D(s.s_star_pixels, radii=6.0, class_ids=DESIRED, labels=labels),
            static=True,
        )
        styles = series_styles(self._n, len(s.joint_names), self._eig, s.estimation)
        for ent, style in styles.items():
            rec.log(ent, style, static=True)

    def _log_opening(self) -> None:
        """Step 0: the prediction (summary and an event); the outcome comes at its step."""
        self._at(0)
        self._summary(self.setup.summary_text)
        if self.setup.prediction_text:
            self._event(Event(0, _level(self._eig), self.setup.prediction_text))

    def _summary(self, text: str) -> None:
        """The Markdown summary, at the current step."""
        self._rec.log("summary", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))

    def _at(self, step: int) -> None:
        """Log what follows at ``step`` only (no sim_time: it is not a control step)."""
        self._rec.reset_time()
        self._rec.set_time("step", sequence=int(step))

    def _event(self, ev: Event) -> None:
        """One line of the events log at its step."""
        self._at(ev.step)
        self._rec.log("events", rr.TextLog(ev.text, level=ev.level))

    # -- handing over (the worker's queue) ----------------------------------------------
    def _submit(self, write, item) -> None:
        """Have the worker run ``write(item)`` after everything handed over before."""
        if self._closed:
            raise ConfigurationError("logging to a recorder after close")
        self._worker.submit(write, item)

    def log_step(self, step: StepLog) -> None:
        """Hand one step to the worker thread (blocks only if it falls 64 items behind); it is
        logged at step ``step.iteration`` of the timeline."""
        self._submit(self._write, step)

    def begin_servo(self, step: int) -> None:
        """The servo phase starts at ``step`` (after an exploration phase): the events found at
        the end (closest approach, leaving the goal) are of the steps handed over from now on,
        and :meth:`close`'s ``outcome.step`` counts the servo's iterations from ``step``."""
        self._offset = as_step(step, "the servo's first step")
        self._submit(self._restart_series, None)

    def log_estimate(self, step, z_hat, bounds, z_true, margin, worst_bound) -> None:
        """A depth estimate at ``step``: per point ẑ_i (m) at ``plots/estimation/depth/estimate``,
        the certified interval of the true depth from the relative bound b_i (|ẑ/z − 1| ≤ b:
        :func:`certified_interval`) at ``…/low`` and ``…/high``, the true depth z_i (m,
        evaluation only; None: not logged) at ``…/true``, and the certificate's ``margin`` and
        ``worst_bound`` (max b_i, drawn clipped to 1) at ``plots/estimation/certificate/…``."""
        z, b = np.asarray(z_hat, float).ravel(), np.asarray(bounds, float).ravel()
        zt = None if z_true is None else np.asarray(z_true, float).ravel()
        if z.size != self._n or b.size != self._n or (zt is not None and zt.size != self._n):
            raise ConfigurationError(f"an estimate needs {self._n} depths, bounds and truths")
        self._submit(
            self._write_estimate, (as_step(step), z, b, zt, float(margin), float(worst_bound))
        )

    def log_event(self, step: int, text: str, level: str = "INFO") -> None:
        """One line of the ``events`` log at ``step`` (level: one of :data:`.events.LEVELS`)."""
        if level not in LEVELS:
            raise ConfigurationError(f"event level {level!r}: not one of {', '.join(LEVELS)}")
        self._submit(self._event, Event(as_step(step), level, str(text)))

    def log_prediction(self, step: int, eigenvalues, text: str, summary_text: str) -> None:
        """A new prediction from ``step`` on (the servo's, after an exploration): the
        eigenvalue plot's values and legend, an event with ``text`` and the summary."""
        self._submit(
            self._write_prediction, (as_step(step), eigenvalues, str(text), str(summary_text))
        )

    # -- writing (in the worker) --------------------------------------------------------
    def _restart_series(self, _) -> None:
        """The series of the end's events start again (the servo phase)."""
        self._norms, self._tnorms = [], []

    def _write_estimate(self, item: tuple) -> None:
        """See :meth:`log_estimate`."""
        rec, (step, z_hat, bounds, z_true, margin, worst_bound) = self._rec, item
        self._at(step)
        low, high = certified_interval(z_hat, bounds)
        rec.log(f"{ESTIMATION_DEPTH}/estimate", rr.Scalars(z_hat))
        rec.log(f"{ESTIMATION_DEPTH}/low", rr.Scalars(low))
        rec.log(f"{ESTIMATION_DEPTH}/high", rr.Scalars(high))
        if z_true is not None:
            rec.log(f"{ESTIMATION_DEPTH}/true", rr.Scalars(z_true))
        rec.log(f"{ESTIMATION_CERTIFICATE}/margin", rr.Scalars([margin]))
        rec.log(f"{ESTIMATION_CERTIFICATE}/worst_bound", rr.Scalars([min(worst_bound, 1.0)]))

    def _write_prediction(self, item: tuple) -> None:
        """See :meth:`log_prediction`."""
        step, eigenvalues, text, summary_text = item
        self._send_columns()  # the buffered rows keep the eigenvalues they were taken with
        self._eig = _real(eigenvalues)
        if self._eig is not None:
            style = series_styles(self._n, 0, self._eig)["plots/prediction"]
            self._rec.log("plots/prediction", style, static=True)
        self._at(step)
        self._summary(summary_text)
        self._event(Event(step, _level(self._eig), text))

    def _write(self, st: StepLog) -> None:
        """See :meth:`log_step`: the image, the points and trails, faults, the series."""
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
        self._path.append(np.asarray(st.T_world_cam, float)[:3, 3])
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
        """The image trails (one polyline per point, px) and the camera's path in the world
        (m), each thinned to at most :data:`TRAIL_VERTICES` vertices spread over the run."""
        hist = np.asarray(self._trail)  # (k, n, 2)
        strips = [t[np.all(np.isfinite(t), axis=1)] for t in np.swapaxes(hist[_thin(hist)], 0, 1)]
        self._rec.log(
            "world/camera/image/trails",
            rr.LineStrips2D(strips, radii=1.0, class_ids=TRAIL, show_labels=False),
        )
        path = np.asarray(self._path)
        self._rec.log(
            "world/camera_path",
            rr.LineStrips3D([path[_thin(path)]], radii=-1.5, colors=fg.rgb(fg.CURRENT)),
        )

    def _send_columns(self) -> None:
        """The buffered series and poses, one columnar send per entity."""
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
                quats = np.array([quat_xyzw(R) for R in T[:, :3, :3]])
                cols = rr.Transform3D.columns(translation=T[:, :3, 3], quaternion=quats)
                self._rec.send_columns(key[2:], indexes=indexes, columns=cols)
            else:
                vals = np.asarray(rows, float)
                cols = rr.Scalars.columns(scalars=vals).partition([vals.shape[1]] * len(vals))
                self._rec.send_columns(key, indexes=indexes, columns=cols)
        self._buf = defaultdict(list)

    # -- closing ---------------------------------------------------------------------------
    def close(self, summary_text: str | None = None, outcome: Ending | None = None) -> None:
        """Drain the queue, log the events known only at the end at their own steps (closest
        approach, left the goal, the outcome at ``begin_servo``'s step + ``outcome.step``) and
        the final summary at the outcome's step, then flush and close every sink, the .rrd file
        first (idempotent). Every wait is bounded and answers signals: a sink that failed or did
        not answer in time is a :class:`~controllers.errors.RecordingError` naming it
        (:mod:`.streams`), raised after the others were closed."""
        if self._closed:
            return
        self._closed = True
        error = self._worker.join()  # bounded: a worker that does not finish is an error
        if error is None:
            self._send_columns()
            if self._trail:
                self._log_trails()
            end = self._last_step
            if outcome is not None and outcome.step is not None:
                end = self._offset + outcome.step
            for ev in run_events(self._norms, self._tnorms, outcome, self._offset):
                self._event(ev)
            if summary_text is not None:
                self._at(end)
                self._summary(summary_text)
        try:
            self._rec.close()  # the files first, then the viewers; every wait bounded
        except RecordingError:
            if error is None:
                raise
        if error is not None:
            raise error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _thin(history: np.ndarray) -> np.ndarray:
    """Indexes of at most :data:`TRAIL_VERTICES` rows of ``history`` spread over it, both ends
    kept."""
    k = min(len(history), TRAIL_VERTICES)
    return np.unique(np.linspace(0, len(history) - 1, k).astype(int))
