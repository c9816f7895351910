"""The recorder as an observer of the servo loop (controllers.servo), and a finished run replayed
through it.

:func:`recorder_observer` makes the :class:`RecorderObserver` of a run; the loop calls
``start``, ``step`` and ``end``. Certify-then-servo goes into the same recording, in the same
layout (``estimation=True`` adds its two plots)::

    obs = recorder_observer(plan, rig, path, image_every, threaded, summary, estimation=True)
    obs.start(setup)                      # the recorder is made: static content, step 0
    obs.log_exploration(step_log)         # each exploration step j, at step j
    obs.log_estimate(j, z_hat, bounds, z_true, margin, worst_bound)   # each check
    obs.log_event(j, "certified at view j", "INFO")
    obs.set_offset(k0)                    # the servo's iteration k is logged at step k0 + k
    servo(rig, sensor, setup2, [obs])     # start again: the same recorder, setup2's
                                          # prediction at step k0; end: the outcome

The runner drives the same through :meth:`RecorderObserver.explore_step` (the ``observe`` of
controllers.exploration.explore), :meth:`~RecorderObserver.refused` and
:meth:`~RecorderObserver.servo_phase`. :func:`record_result` writes a finished free-camera run.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError
from controllers.lie import invert, offset_pose, so3_log
from scenarios.recording.events import as_step, run_end
from scenarios.recording.lab import robot_links, scene_shapes
from scenarios.recording.meshes import robot_mesh_parts
from scenarios.recording.recorder import Recorder, RecorderSetup, StepLog
from scenarios.recording.sinks import RRD_ONLY, RerunSinks


def prediction_line(prediction) -> str:
    """One line: the analysis' verdict at s* (for the events log at step 0)."""
    if prediction.stable:
        return f"prediction: STABLE (max Re λ = {prediction.max_real:+.4f} < 0)"
    return (
        f"prediction: UNSTABLE ({prediction.n_unstable} eigenvalue(s) of Q > 0, "
        f"max Re λ = {prediction.max_real:+.4f})"
    )


def recorder_setup(
    setup,
    size,
    points,
    text: str,
    plate=None,
    mesh_parts=(),
    shapes=(),
    joints=(),
    estimation: bool = False,
) -> RecorderSetup:
    """The :class:`RecorderSetup` of a servo run (``setup``: controllers.servo.ServoSetup):
    image ``size`` (W, H) px, target ``points`` in the world (n, 3) m, the opening Markdown,
    the target's (T_world_target, plate size in m), the Panda's parts (none: the free camera)
    and whether the run has an ``estimation`` phase."""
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
        estimation=bool(estimation),
    )


class RecorderObserver:
    """Hands every step of the loop (controllers.servo) to a :class:`~.recorder.Recorder`, made
    by ``make_recorder(setup, text)`` when the run starts (it needs the setup: s*, K, the
    prediction) and closed at the end with the observation beside the prediction
    (``summary(setup, result)``, or ``summary(setup, result, exploration)`` once an exploration
    is known: Markdown) and the events. ``link_poses(q)``: the robot's link poses at joint
    positions q (None: no robot). An exploration phase before the servo is logged through the
    same recorder (module docstring)."""

    def __init__(self, make_recorder, summary, link_poses=None) -> None:
        self._make = make_recorder
        self._summary = summary
        self._poses = link_poses
        self._recorder = None
        self._setup = None
        self._offset = 0
        self._exploration = None

    @property
    def recorder(self) -> Recorder | None:
        """The recorder of this run (None until :meth:`start`)."""
        return self._recorder

    @property
    def offset(self) -> int:
        """The step at which the servo's iteration 0 is logged (:meth:`set_offset`; default 0)."""
        return self._offset

    def start(self, setup) -> None:
        """The run starts with ``setup`` (controllers.servo.ServoSetup). Idempotent: the first
        call makes the recorder (static content, the prediction at step 0); later calls (the
        servo after an exploration) keep it, and a new setup's prediction is logged at the
        offset step (an event, the summary, the eigenvalue plot from there on)."""
        if self._recorder is None:
            self._recorder = self._make(setup, self._text(setup, None))
            if self._offset:
                self._recorder.begin_servo(self._offset)
        elif setup is not self._setup:
            self._recorder.log_prediction(
                self._offset,
                setup.prediction.eigenvalues,
                prediction_line(setup.prediction),
                self._text(setup, None),
            )
        self._setup = setup

    def set_offset(self, k0: int) -> None:
        """Log the servo's iteration k at step ``k0 + k`` of the ``step`` timeline, and its events
        and outcome at their offset steps; call it after the exploration's last step (< k0) and
        before the servo loop (or before ``start``). The default 0 changes nothing."""
        self._offset = as_step(k0, "the step offset")
        if self._recorder is not None:
            self._recorder.begin_servo(self._offset)

    def link_poses(self, q) -> dict[str, np.ndarray] | None:
        """The robot's link poses T_world_link at joint positions ``q`` (rad), for a
        :class:`~.recorder.StepLog`; None for the free camera (or without q)."""
        return None if self._poses is None or q is None else self._poses(q)

    def _started(self) -> Recorder:
        if self._recorder is None:
            raise ConfigurationError("the recorder observer is not started (call start(setup))")
        return self._recorder

    def log_exploration(self, step_log: StepLog) -> None:
        """One exploration step, logged at step ``step_log.iteration`` (no offset) through the
        same path as the servo's steps: the robot, the wrist image, the current points and
        their trails, the camera's pose and path, the series."""
        self._started().log_step(step_log)

    def log_estimate(self, step, z_hat, bounds, z_true, margin, worst_bound) -> None:
        """A depth estimate at ``step`` (no offset): per point ẑ_i (m), the certified interval
        of the true depth from the relative bound b_i and the true depth z_i (m, evaluation
        only) under ``plots/estimation/depth/``, the certificate's margin and worst bound
        under ``plots/estimation/certificate/`` (:meth:`.recorder.Recorder.log_estimate`)."""
        self._started().log_estimate(step, z_hat, bounds, z_true, margin, worst_bound)

    def log_event(self, step: int, text: str, level: str = "INFO") -> None:
        """One line of the run's events log at ``step`` (no offset), e.g. "certified at view 12"
        (INFO) or "not certified: …" (WARN)."""
        self._started().log_event(step, text, level)

    def step(self, rec) -> None:
        """One servo iteration (controllers.servo.StepRecord), logged at step offset + k."""
        f = rec.frame
        act = None if rec.rig is None else rec.rig.actuation
        n_joints = 0 if f.q is None else len(f.q)
        self._started().log_step(
            StepLog(
                iteration=self._offset + rec.iteration,
                time=f.time,
                pixels=rec.measurement.pixels,
                seen=rec.measurement.seen,
                feature_error_px=rec.feature_error_px,
                twist=rec.twist,
                qdot=np.zeros(n_joints) if act is None else act,
                pose_translation=rec.translation_error,
                pose_rotation=so3_log(rec.R_error),
                T_world_cam=f.T_world_cam,
                link_poses=self.link_poses(f.q),
                image=f.image,
                events=tuple(rec.measurement.events),  # the sensor's injected faults
            )
        )

    def end(self, result) -> None:
        """Close the recorder: the summary with the observation, the events at their steps."""
        if self._recorder is not None:
            self._recorder.close(self._text(self._setup, result), run_end(result))

    def _text(self, setup, result) -> str:
        if self._exploration is None:
            return self._summary(setup, result)
        return self._summary(setup, result, self._exploration)

    # -- certify-then-servo as the runner drives it (controllers.exploration) --------------
    def explore_step(self, step) -> None:
        """One exploration period (controllers.exploration.ExplorationStep) at its step: the
        step (:meth:`log_exploration`; the true feature error (px) and pose error from the
        frame), and at a certificate check the estimate (:meth:`log_estimate`; the truth is
        the setup's z*) with a "certified" event when the certificate holds."""
        setup, f, meas = self._setup, step.frame, step.measurement
        T = invert(np.asarray(setup.T_world_cam_star)) @ f.T_world_cam
        self.log_exploration(
            StepLog(
                iteration=step.step,
                time=f.time,
                pixels=meas.pixels,
                seen=meas.seen,
                feature_error_px=np.linalg.norm(f.pixels - setup.p_star_exact, axis=1),
                twist=step.twist,
                qdot=np.zeros(0 if f.q is None else len(f.q)),
                pose_translation=T[:3, 3],
                pose_rotation=so3_log(T[:3, :3]),
                T_world_cam=f.T_world_cam,
                link_poses=self.link_poses(f.q),
                image=f.image,
                events=tuple(meas.events),
            )
        )
        c = step.check
        if c is not None:
            cert = c.certificate
            self.log_estimate(
                step.step, c.z_hat, c.bounds, setup.z_star, cert.margin, cert.worst_bound
            )
            if cert.holds:
                text = f"certified at view {c.view}: worst bound {cert.worst_bound:.4f}"
                self.log_event(step.step, f"{text} < margin {cert.margin:.4f}", "INFO")

    def refused(self, exploration) -> None:
        """The certificate was refused (controllers.exploration.ExplorationResult): a WARN
        event at the exploration's last step; the outcome comes right after it."""
        self._exploration = exploration
        self.log_event(
            max(exploration.steps - 1, 0), f"not certified: {exploration.reason}", "WARN"
        )
        self.set_offset(exploration.steps)

    def servo_phase(self, setup, exploration) -> None:
        """The servo (``setup``: its ServoSetup) starts after a certified exploration of
        ``exploration.steps`` periods: its iteration k is logged at step exploration.steps + k
        and its prediction at its first step (:meth:`set_offset`, :meth:`start`)."""
        self._exploration = exploration
        self.set_offset(exploration.steps)
        self.start(setup)


def panda_visuals(rig):
    """The Panda's visual meshes, the lab's shapes, the link-pose function and the joint
    names, for recording a run of the PandaRig ``rig``."""
    from sim.robot_description import ARM_JOINT_NAMES, panda_urdf_path, share_dir

    parts = robot_mesh_parts(panda_urdf_path(), share_dir())
    shapes = scene_shapes(rig.world.model)
    links = robot_links(parts, shapes)
    kin = rig.kinematics

    def link_poses(q):
        return kin.link_poses(q, links)

    return parts, shapes, link_poses, ARM_JOINT_NAMES


def recorder_observer(
    plan,
    rig,
    rrd_path: Path,
    image_every: int,
    threaded: bool,
    summary,
    sinks: RerunSinks = RRD_ONLY,
    estimation: bool | None = None,
) -> RecorderObserver:
    """The recorder of a run (``plan``: scenarios.core.plan.RunPlan: its name, world, image
    size, target points and plate): the robot's meshes, the lab and the link poses for the
    Panda, none for the free camera; ``summary(setup, result[, exploration])`` gives the
    Markdown text; ``sinks``: where else it streams (:func:`.sinks.rerun_sinks`);
    ``estimation``: the run has an estimation phase, its plots in the layout (None: the plan
    has one)."""
    parts, shapes, link_poses, joints = (), (), None, ()
    if plan.world == "panda":
        parts, shapes, link_poses, joints = panda_visuals(rig)
    if estimation is None:
        estimation = plan.estimation is not None

    def make(setup, text: str) -> Recorder:
        return Recorder(
            rrd_path,
            recorder_setup(
                setup,
                plan.image_size,
                plan.target_points,
                text,
                plan.target_plate if parts else None,
                parts,
                shapes,
                joints,
                estimation,
            ),
            recording_name=plan.name,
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
    sinks: RerunSinks = RRD_ONLY,
) -> Path:
    """Write a finished run (controllers.servo.ServoResult of a rig without a robot) through
    the same recorder and layout as a live run: its trace replayed step by step (the camera
    pose from the pose error, the per-point error in px from the exact projection), then the
    events and the outcome at their steps. ``size``: the image (W, H) px; ``points_world``:
    the target points (n, 3) m."""
    from controllers.camera import project_to_pixels
    from controllers.lie import transform_points

    setup, tr = result.setup, result.trace
    X = np.asarray(points_world, float)
    rs = recorder_setup(setup, size, X, text or _markdown(name, result, None))
    with Recorder(path, rs, recording_name=name, threaded=False, sinks=sinks) as rec:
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
