"""The Rerun recording of a closed-loop run: one recorder and one layout for both worlds (the
MuJoCo Panda and the free-flying camera, which simply has no robot), with or without an
estimation phase before the servo. Other packages import from here only.

Modules: :mod:`.meshes` (the robot's COLLADA meshes), :mod:`.lab` (the scene's shapes and
static 3-D content), :mod:`.layout` (the blueprint, the series' styles), :mod:`.recorder`
(:class:`StepLog`, :class:`RecorderSetup`, :class:`Recorder`), :mod:`.events` (the run's end
and its events), :mod:`.sinks` (Rerun's script options, the worker thread), :mod:`.readback`
(reading an .rrd back), :mod:`.observer` (the servo loop's observer, a finished run).

Entity paths (hierarchical, as in Rerun's own examples):

    world/robot/<link>/<part>        the Panda's visual meshes (example-robot-data .dae, with
                                     their colours), posed each step (Transform3D per link)
    world/scene/<geom>               tables, target board, dots, cards and posts (static, MuJoCo)
    world/target/plate               the target's plate (static, in the target frame)
    world/target_points              the target's feature points in the world (static)
    world/desired_camera             T_world_cam* with a ghost frustum (green): the goal
    world/camera                     T_world_cam, the optical frame (x right, y down, z forward)
    world/camera_path                the camera's positions so far (LineStrips3D, m, magenta)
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
    plots/estimation/depth/…         (estimation only) per point: estimate ẑ_i, low and high
                                     ends of the certified interval of z_i, true z_i (m)
    plots/estimation/certificate/…   (estimation only) margin and worst bound max b_i
    summary                          Markdown: the prediction from step 0, the outcome at its step
    events                           TextLog: prediction (step 0), closest approach, left the
                                     goal, faults, certified or not, the outcome (at their steps)

Timelines: ``step`` (iteration; an exploration's steps first, then the servo's iteration k at
step k0 + k) and ``sim_time`` (simulated seconds). Units: mm and degrees, as in the figures.
"""

from scenarios.recording.events import Ending, Event, run_end, run_events
from scenarios.recording.layout import BOUND_DRAW_MAX, certified_interval
from scenarios.recording.meshes import load_collada, robot_mesh_parts
from scenarios.recording.observer import RecorderObserver, record_result, recorder_observer
from scenarios.recording.readback import blueprint_views, entity_paths, read_component
from scenarios.recording.recorder import Recorder, RecorderSetup, StepLog
from scenarios.recording.sinks import RerunSinks, add_rerun_args, rerun_sinks, teardown

__all__ = [
    "BOUND_DRAW_MAX",
    "Ending",
    "Event",
    "Recorder",
    "RecorderObserver",
    "RecorderSetup",
    "RerunSinks",
    "StepLog",
    "add_rerun_args",
    "blueprint_views",
    "certified_interval",
    "entity_paths",
    "load_collada",
    "read_component",
    "record_result",
    "recorder_observer",
    "rerun_sinks",
    "robot_mesh_parts",
    "run_end",
    "run_events",
    "teardown",
]
