"""The recording as a user sees it: the robot drawn where MuJoCo has it, the wrist image and
its overlays aligned, the events at their steps, one layout for both worlds, Rerun's options."""

from __future__ import annotations

import argparse
import dataclasses
import math
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest

from controllers.errors import ConfigurationError
from controllers.outcome import Outcome
from scenarios.core.plan import build_rig
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case
from scenarios.recording import (
    Ending,
    add_rerun_args,
    entity_paths,
    load_collada,
    read_component,
    rerun_sinks,
    robot_mesh_parts,
    run_events,
)
from sim.robot_description import panda_urdf_path, resolve_package_uri, share_dir


def _matrix(quat_xyzw, translation) -> np.ndarray:
    x, y, z, w = np.asarray(quat_xyzw, float) / np.linalg.norm(quat_xyzw)
    T = np.eye(4)
    T[:3, :3] = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ]
    T[:3, 3] = translation
    return T


def _rpy(r, p, y) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = map(
        float, (np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y))
    )
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _urdf_visual_origins() -> dict[str, np.ndarray]:
    """link → T_link_visual, read from the URDF text itself (not through Pinocchio)."""
    out = {}
    for link in ET.parse(panda_urdf_path()).getroot().findall("link"):
        vis = link.find("visual")
        if vis is None:
            continue
        T = np.eye(4)
        org = vis.find("origin")
        if org is not None:
            T[:3, :3] = _rpy(*map(float, org.get("rpy", "0 0 0").split()))
            T[:3, 3] = [float(v) for v in org.get("xyz", "0 0 0").split()]
        out[link.get("name")] = T
    return out


def _logged_transforms(path, entity: str) -> dict[int | None, np.ndarray]:
    q = read_component(path, entity, "Transform3D:quaternion")
    t = read_component(path, entity, "Transform3D:translation")
    return {s: _matrix(a[0], b[0]) for (s, a), (_, b) in zip(q, t)}


def _angle_deg(R: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, max(-1.0, (np.trace(R) - 1) / 2))))


def test_every_logged_link_mesh_sits_on_mujocos_body(tmp_path):
    """The hand bug (issue 11 §1): each logged mesh pose (link transform per step ∘ static
    part transform, read back from the .rrd) equals MuJoCo's body pose ∘ the URDF's visual
    origin, to < 1 mm and < 0.5°, at several steps of a moving run."""
    import mujoco

    scn = dataclasses.replace(load_case("paper_unstable"), steps=40)
    res = run(scn, RunOptions(out=tmp_path, ideal_features=True, record=True, quiet=True))
    rig = build_rig(scn)
    model = rig.world.model
    rig.close()
    data = mujoco.MjData(model)
    origins = _urdf_visual_origins()
    parts = robot_mesh_parts(panda_urdf_path(), share_dir())
    assert {p.link for p in parts} >= {"panda_hand", "panda_link7", "panda_leftfinger"}
    from sim.robot_description import ARM_JOINT_NAMES

    checked = 0
    for part in parts:
        links = _logged_transforms(res.rrd_path, f"/world/robot/{part.link}")
        T_link_part = _logged_transforms(res.rrd_path, f"/world/robot/{part.entity}")[None]
        for k in (0, 20, 39):
            for name, qk in zip(ARM_JOINT_NAMES, res.trace.q[k]):
                data.qpos[model.joint(name).qposadr[0]] = qk
            mujoco.mj_kinematics(model, data)
            body = model.body(part.link).id
            T_body = np.eye(4)
            T_body[:3, :3] = data.xmat[body].reshape(3, 3)
            T_body[:3, 3] = data.xpos[body]
            expected = T_body @ origins[part.link]
            logged = links[k] @ T_link_part
            assert np.linalg.norm(logged[:3, 3] - expected[:3, 3]) < 1e-3, (part.entity, k)
            assert _angle_deg(logged[:3, :3].T @ expected[:3, :3]) < 0.5, (part.entity, k)
            checked += 1
    assert checked == 3 * len(parts) >= 33


def test_visual_meshes_are_the_coloured_dae_files():
    """Rerun's Asset3D reads no COLLADA: the .dae visuals are read into Mesh3D, with their
    colours (the hand is white and dark grey) and the hand's real size (~0.2 m wide)."""
    hand = load_collada(
        resolve_package_uri(
            "package://example-robot-data/robots/panda_description/meshes/visual/hand.dae"
        )
    )
    extent = hand.vertices.max(axis=0) - hand.vertices.min(axis=0)
    assert 0.19 < extent[1] < 0.22 and 0.05 < extent[0] < 0.08
    colours = {tuple(c) for c in hand.colours}
    assert (len(colours) >= 2 and (255, 255, 255) in colours) or (230, 234, 237) in colours
    assert any(max(c) < 100 for c in colours)  # the dark parts
    assert np.allclose(np.linalg.norm(hand.normals, axis=1), 1.0, atol=1e-3)
    assert hand.triangles.max() < len(hand.vertices)


@pytest.mark.render
def test_wrist_image_and_overlays_are_aligned(tmp_path):
    """The logged image (decoded back from the .rrd) has the Pinhole's resolution, and the
    logged current points sit on the dots' centroids in that image (< 1.5 px)."""
    scn = dataclasses.replace(load_case("paper_stable"), steps=4)
    res = run(scn, RunOptions(out=tmp_path, record=True, image_every=1, quiet=True))
    path = res.rrd_path
    ((_, resolution),) = read_component(path, "/world/camera/image", "Pinhole:resolution")
    images = dict(read_component(path, "/world/camera/image/rgb", "EncodedImage:blob"))
    points = dict(read_component(path, "/world/camera/image/current", "Points2D:positions"))
    for k in (0, 3):
        img = cv2.imdecode(np.frombuffer(bytes(images[k][0]), np.uint8), cv2.IMREAD_GRAYSCALE)
        assert (img.shape[1], img.shape[0]) == tuple(int(v) for v in resolution[0])
        _, dark = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        _, _, stats, centroids = cv2.connectedComponentsWithStats(dark)
        blobs = centroids[1:][(stats[1:, cv2.CC_STAT_AREA] > 30)]
        logged = np.asarray(points[k], float)
        assert len(logged) == scn.target.n_points
        d = np.linalg.norm(logged[:, None, :] - blobs[None], axis=2).min(axis=1)
        assert d.max() < 1.5, d


def test_events_at_their_steps():
    """Closest approach at the minimum, leaving the goal when ‖t‖ passes 10 × its start
    (after the minimum), the outcome at its step."""
    k = np.arange(300)
    e = np.where(k < 100, 30 * 0.95**k, 30 * 0.95**100 * 1.05 ** (k - 100))
    t = np.where(k < 100, 1e-3 * 0.95**k, 1e-3 * 0.95**100 * 1.05 ** (k - 100))
    ev = run_events(e, t, Ending(Outcome.DIVERGED, 290, "grew"))
    assert [x.step for x in ev] == [
        100,
        100 + int(np.ceil(np.log(10 / 0.95**100) / np.log(1.05))),
        290,
    ]
    assert ev[0].text.startswith("closest approach") and ev[1].text.startswith("left the goal")
    assert ev[2].level == "ERROR" and "diverged" in ev[2].text
    ok = run_events(30 * 0.9**k, 1e-3 * 0.9**k, Ending(Outcome.CONVERGED, 250, "done"))
    assert [x.level for x in ok] == ["INFO", "INFO"]  # no departure for a converging run


def test_free_camera_recording_uses_the_same_layout_steps_and_units(tmp_path):
    """A paper free-camera run through the one recorder: timeline step, a recording name,
    mm (the start is −1 mm per axis), the log10 error, the prediction at step 0 and the
    outcome revealed only at its step."""
    from scenarios.paper import common as pc
    from scenarios.recording import RerunSinks, record_result

    scn = pc.free_paper("stable", name="stable_clean", steps=400)
    res = run(scn, RunOptions(quiet=True))
    path = pc.record_run(res, scn, tmp_path / "stable_clean.rrd")
    # --save (rr.script_add_args) tees the same recording into a second file
    copy = tmp_path / "copy.rrd"
    record_result(
        res.result,
        tmp_path / "b.rrd",
        "b",
        (scn.camera.width, scn.camera.height),
        scn.target.points_in(scn.T_world_target),
        sinks=RerunSinks(save=copy),
    )
    assert entity_paths(copy) == entity_paths(tmp_path / "b.rrd")
    paths = entity_paths(path)
    for ent in (
        "/plots/feature_error_log10/norm",
        "/plots/prediction",
        "/events",
        "/world/desired_camera/frustum",
        "/world/camera/image/desired",
        "/world/camera_path",
    ):
        assert ent in paths
    assert not any(p.startswith(("/world/robot", "/plots/estimation")) for p in paths)
    tr = read_component(path, "/plots/pose_error/translation", "Scalars:scalars")
    assert tr[0][0] == 0 and np.allclose(tr[0][1], [-1.0, -1.0, -1.0], atol=1e-6)
    names = [v for _, v in read_component(path, "/__properties", "RecordingInfo:name")]
    assert ["stable_clean"] in names or "stable_clean" in names
    summary = dict(read_component(path, "/summary", "TextDocument:text"))
    assert "Observation" not in summary[0][0] and "Prediction" in summary[0][0]
    end = res.outcome_iteration
    assert res.outcome is Outcome.CONVERGED and "converged" in summary[end][0]
    events = read_component(path, "/events", "TextLog:text")
    assert events[0][0] == 0 and "STABLE" in events[0][1][0]
    assert (end, [f"outcome: converged at step {end}: {res.result.reason}"]) in events


def test_rerun_script_options(tmp_path):
    """rr.script_add_args on the scripts' parser; --save tees a second file; --stdout and a
    non-.rrd --save are refused with one clear message."""
    p = argparse.ArgumentParser()
    add_rerun_args(p)
    sinks = rerun_sinks(p.parse_args(["--save", str(tmp_path / "copy.rrd")]))
    assert sinks.save == tmp_path / "copy.rrd" and not sinks.connect and not sinks.serve
    assert rerun_sinks(p.parse_args(["--connect"])).connect
    with pytest.raises(ConfigurationError, match="stdout"):
        rerun_sinks(p.parse_args(["--stdout"]))
    with pytest.raises(ConfigurationError, match=r"\.rrd"):
        rerun_sinks(p.parse_args(["--save", "x.txt"]))


def test_reproduce_paper_writes_its_block_only_with_readme(tmp_path):
    """The block goes to its page only with --readme (publish is what main calls)."""
    from scenarios.core import readme_blocks
    from scenarios.paper import reproduce as reproduce_paper

    page = tmp_path / "reproduction.md"
    assert reproduce_paper.publish("| a | b |", False, page) is None
    assert not page.exists()
    assert reproduce_paper.publish("| a | b |", True, page) == page
    assert readme_blocks.read_block(reproduce_paper.BLOCK, page) == "| a | b |"
    assert readme_blocks.page(reproduce_paper.BLOCK).name == "reproduction.md"


def test_sensor_faults_show_in_the_recording_at_their_steps(tmp_path):
    """A fault is an event of the recording at the step it happens (issue 12: the recording
    shows the fault as it happens)."""
    import dataclasses

    from controllers.sensors import FaultConfig
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    scn = dataclasses.replace(
        load_case("free_paper_stable"), faults=FaultConfig(drop_rate=0.2), steps=60
    )
    res = run(scn, RunOptions(out=tmp_path, seed=3))
    events = read_component(res.rrd_path, "/events", "TextLog:text")
    faults = [(k, t[0]) for k, t in events if t[0].startswith("fault:")]
    first = res.summary["fault_events"]  # per fault: count and first iteration
    assert faults and all("dropped_frame" in t for _, t in faults)
    assert len(faults) == sum(v["count"] for v in first.values())
    assert min(k for k, _ in faults) == min(v["first_iteration"] for v in first.values())
