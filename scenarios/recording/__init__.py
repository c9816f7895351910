"""The Rerun recorder of every run: meshes, lab, layout, recorder, events, sinks, read-back.

The names other packages use are re-exported here (``from scenarios.recording import ...``).
"""

from scenarios.recording.recorder import (
    RerunSinks,
    RunEnd,
    add_rerun_args,
    entity_paths,
    load_collada,
    read_component,
    record_result,
    recorder_observer,
    rerun_sinks,
    robot_mesh_parts,
    run_end,
    run_events,
    teardown,
)

__all__ = [
    "RerunSinks",
    "RunEnd",
    "add_rerun_args",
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
