"""The MuJoCo world: scene, joint-velocity tracking, camera conventions, targets."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from controllers.camera import Intrinsics
from controllers.errors import ConfigurationError, InvalidInputError, RenderingUnavailableError
from controllers.lie import invert
from sim import world as world_mod
from sim.gl import mujoco  # never `import mujoco` before sim (MUJOCO_GL)
from sim.ik import camera_pose, solve_camera_ik
from sim.robot_description import ARM_JOINT_NAMES
from sim.scene import (
    Q_VIEW,
    T_HAND_CAM,
    CameraConfig,
    default_T_world_cam,
    default_T_world_target,
)
from sim.targets import (
    T_target_cam_facing,
    Target,
    default_posts_target,
    default_texture_path,
    planar_dot_target,
    texture_image,
)
from sim.world import World, WorldConfig


@pytest.fixture(scope="module")
def world() -> World:
    w = World()
    yield w
    w.close()


def test_base_at_world_origin_and_joints_by_name(world):
    m = world.model
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    b = m.body("panda_link0").id
    assert np.allclose(d.xpos[b], 0.0) and np.allclose(d.xmat[b].reshape(3, 3), np.eye(3))
    assert world.joint_names == ARM_JOINT_NAMES
    assert m.nu == 7 and m.nq == 7  # fingers are fixed (welded open)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert np.allclose(world.joint_limits[3], [-3.0718, -0.0698])
    assert all(m.body_gravcomp[m.body(n).id] == 1 for n in ("panda_link3", "panda_hand"))
    for name in ("panda_link8", "panda_hand", "panda_hand_tcp"):  # fusestatic off
        assert m.body(name).id > 0


def test_camera_pose_is_hand_times_T_HAND_CAM(world):
    obs = world.reset(Q_VIEW)
    assert np.allclose(obs.T_world_cam, world.T_world_hand() @ T_HAND_CAM, atol=1e-9)
    # looks along the gripper axis (hand +z)
    assert np.allclose(obs.T_world_cam[:3, 2], world.T_world_hand()[:3, 2], atol=1e-12)
    assert world.intrinsics == Intrinsics.from_fovy(60.0, 640, 480)


def test_joint_velocity_tracking(world):
    world.reset(Q_VIEW)
    t = np.arange(150) * 0.02
    amp = np.array([0.3, 0.25, 0.3, 0.3, 0.5, 0.5, 0.6])
    freq = np.array([0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.1])
    errs, q_cmd = [], Q_VIEW.copy()
    for k, tk in enumerate(t):
        cmd = amp * np.sin(2 * np.pi * freq * (tk + 0.02))
        obs = world.step(cmd)
        q_cmd = q_cmd + 0.02 * amp * np.sin(2 * np.pi * freq * (tk + 0.02))
        if k >= 10:
            errs.append(obs.dq - cmd)
    rms = float(np.sqrt(np.mean(np.square(errs))))
    print(f"joint-velocity tracking RMS error: {rms:.2e} rad/s")
    assert rms < 0.02  # measured ~2e-3 rad/s (sinusoids up to 0.6 rad/s, 1.1 Hz)
    assert np.abs(world.q - q_cmd).max() < 0.01


def test_step_holds_command_and_reset_is_deterministic(world):
    world.reset(Q_VIEW)
    cmd = np.array([0.1, -0.1, 0.05, 0.1, -0.2, 0.1, 0.3])
    for _ in range(25):
        obs = world.step(cmd)
    assert obs.time == pytest.approx(0.5)
    assert np.allclose(obs.dq, cmd, atol=5e-3)
    q_a = obs.q.copy()
    world.reset(Q_VIEW)
    for _ in range(25):
        obs = world.step(cmd)
    assert np.array_equal(obs.q, q_a)
    assert not obs.q.flags.writeable and obs.image is None


def test_bad_inputs_raise(world):
    with pytest.raises(InvalidInputError):
        world.step(np.zeros(6))
    with pytest.raises(InvalidInputError):
        world.step(np.full(7, np.nan))
    with pytest.raises(InvalidInputError):
        world.step(np.zeros(7), duration=0.003)
    with pytest.raises(InvalidInputError):
        world.reset(np.zeros(7))  # joint 4 must be < -0.0698
    with pytest.raises(ConfigurationError):
        WorldConfig(control_period=0.021)
    with pytest.raises(ConfigurationError):
        CameraConfig(fovy_deg=0.0)


def test_desired_pose_reachable_comfortably(world):
    T_des = world.T_world_cam_facing_target(0.9)
    assert np.allclose(T_des, default_T_world_cam(), atol=1e-12)
    res = solve_camera_ik(world.model, T_des, Q_VIEW, q_rest=Q_VIEW)
    assert res.converged
    lim = world.joint_limits
    margin = np.minimum(res.q - lim[:, 0], lim[:, 1] - res.q).min()
    assert margin > 0.8
    assert np.allclose(camera_pose(world.model, res.q), T_des, atol=1e-5)
    assert np.abs(res.q - Q_VIEW).max() < 0.01
    proj = world.project_target(T_des)
    assert proj.in_view.all() and np.allclose(proj.depths, 0.9)


def test_posts_target_depths_at_reference_pose():
    tgt = default_posts_target()
    T_des = default_T_world_target() @ tgt.T_target_cam_reference
    with World(WorldConfig(target=tgt)) as w:
        res = solve_camera_ik(w.model, T_des, Q_VIEW, q_rest=Q_VIEW)
        assert res.converged
        w.reset(res.q)
        proj = w.project_target()
    assert np.allclose(proj.depths, [0.83, 0.95, 0.87, 0.91, 0.85, 0.93], atol=1e-4)
    assert np.ptp(tgt.points[:, 2]) > 0.1  # genuinely non-planar


def test_from_camera_points_round_trip():
    rng = np.random.default_rng(3)
    s = rng.uniform(-0.15, 0.15, size=(6, 2))
    Z = np.linspace(0.83, 0.95, 6)
    P = Z[:, None] * np.c_[s, np.ones(6)]
    tgt = Target.from_camera_points(P)
    back = (invert(tgt.T_target_cam_reference)[:3, :3] @ tgt.points.T).T + invert(
        tgt.T_target_cam_reference
    )[:3, 3]
    assert np.allclose(back, P)
    assert np.allclose(tgt.T_target_cam_reference, T_target_cam_facing(0.98))
    with pytest.raises(InvalidInputError):
        Target.from_camera_points(-P)


def test_committed_texture_matches_generator():
    import cv2

    committed = cv2.imread(str(default_texture_path()), cv2.IMREAD_COLOR)[:, :, ::-1]
    assert np.array_equal(committed, texture_image(planar_dot_target()))


def test_texture_dots_where_the_layout_says():
    tgt = planar_dot_target()
    img = texture_image(tgt)[:, :, 0].astype(float)
    rows, cols = img.shape
    w, h = tgt.plate_size
    for (x, y, _), r in zip(tgt.points, tgt.radii):
        c, rr = (x + w / 2) / w * cols - 0.5, (h / 2 - y) / h * rows - 0.5
        R = int(r / w * cols) + 3
        sub = 255.0 - img[int(rr) - R : int(rr) + R + 1, int(c) - R : int(c) + R + 1]
        yy, xx = np.mgrid[int(rr) - R : int(rr) + R + 1, int(c) - R : int(c) + R + 1]
        assert (xx * sub).sum() / sub.sum() == pytest.approx(c, abs=0.01)
        assert (yy * sub).sum() / sub.sum() == pytest.approx(rr, abs=0.01)


def test_missing_gl_raises_rendering_unavailable(monkeypatch):
    def broken(*args, **kwargs):
        raise RuntimeError("Failed to initialize EGL")

    monkeypatch.setattr(world_mod.mujoco, "Renderer", broken)
    w = World()
    with pytest.raises(RenderingUnavailableError, match="libegl1"):
        w.render_wrist()
    assert w.step(np.zeros(7)).image is None  # physics and ideal features still work


def test_broken_gl_platform_in_subprocess():
    code = textwrap.dedent(
        """
        from controllers.errors import RenderingUnavailableError
        try:
            from sim.world import World

            World().render_wrist()
        except RenderingUnavailableError as e:
            print("RAISED", "libegl1" in str(e))
        """
    )
    env = {"MUJOCO_GL": "osmesa", "PYOPENGL_PLATFORM": "osmesa"}
    import os

    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    assert "RAISED True" in out.stdout, out.stdout + out.stderr
