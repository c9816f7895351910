"""Tests of controllers.kinematics (Pinocchio Panda + wrist camera).

Uses a stand-in T_hand_cam defined here; the scene's T_HAND_CAM (sim.scene) is used only by the
MuJoCo cross-checks at the bottom.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers.errors import (
    ConfigurationError,
    IBVSError,
    InvalidInputError,
    NonFiniteError,
    ShapeMismatchError,
)
from controllers.kinematics import (
    DLSConfig,
    IKConvergenceError,
    PandaKinematics,
    inverse_kinematics,
    offset_pose,
    twist_to_joint_velocities,
)
from controllers.lie import pose_error as _pose_error
from sim.robot_description import (
    ARM_JOINT_NAMES,
    FINGER_JOINT_NAMES,
    HAND_LINK,
    panda_urdf_path,
    share_dir,
)


def pose_error(T_a, T_b):
    """(translation distance m, rotation angle rad) between two poses."""
    t, r = _pose_error(T_a, T_b)
    return float(np.linalg.norm(t)), float(np.linalg.norm(r))


def stand_in_T_hand_cam() -> np.ndarray:
    """5 cm along hand x and +5 cm along hand z, rotated 90° about z (a generic, non-trivial
    rotation so that frame mistakes show)."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.array([0.0, 0.0, np.pi / 2]))
    T[:3, 3] = [0.05, 0.0, 0.05]
    return T


FINGERS = {n: 0.02 for n in FINGER_JOINT_NAMES}


def make_kin(names=ARM_JOINT_NAMES, T_hand_cam=None, **kw) -> PandaKinematics:
    return PandaKinematics.from_urdf(
        panda_urdf_path(),
        share_dir(),
        stand_in_T_hand_cam() if T_hand_cam is None else T_hand_cam,
        names,
        HAND_LINK,
        FINGERS,
        **kw,
    )


@pytest.fixture(scope="module")
def kin() -> PandaKinematics:
    return make_kin()


def random_qs(kin: PandaKinematics, n: int, seed: int = 0, margin: float = 0.05) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(kin.q_lower + margin, kin.q_upper - margin, size=(n, 7))


def fd_camera_twist(kin: PandaKinematics, q, qdot, eps: float = 1e-5) -> np.ndarray:
    """Central finite difference of the camera pose along q̇: log6(T(q−εq̇)⁻¹ T(q+εq̇)) / 2ε,
    a twist expressed in the camera frame (error O(ε²))."""
    Tm = pin.SE3(kin.camera_pose(q - eps * qdot))
    Tp = pin.SE3(kin.camera_pose(q + eps * qdot))
    return pin.log6(Tm.actInv(Tp)).vector / (2 * eps)


# ---- model construction ---------------------------------------------------------------------


def test_fingers_locked_nq_is_7(kin):
    assert kin.nq == 7
    assert kin.camera_jacobian(kin.q_mid()).shape == (6, 7)
    assert dict(kin.locked_joints) == FINGERS
    # the full URDF has 9 (the fingers): the reduction actually happened
    assert pin.buildModelFromUrdf(str(panda_urdf_path())).nq == 9


def test_limits_from_urdf(kin):
    full = pin.buildModelFromUrdf(str(panda_urdf_path()))
    for i, n in enumerate(kin.arm_joint_names):
        j = full.joints[full.getJointId(n)]
        assert kin.q_lower[i] == full.lowerPositionLimit[j.idx_q]
        assert kin.q_upper[i] == full.upperPositionLimit[j.idx_q]
        assert kin.v_max[i] == full.velocityLimit[j.idx_q]
    # Panda datasheet values: joint 4 upper limit −0.0698, joint 1 velocity 2.175 rad/s
    assert kin.q_upper[kin.q_index("panda_joint4")] == pytest.approx(-0.0698)
    assert kin.v_max[kin.q_index("panda_joint1")] == pytest.approx(2.175)
    with pytest.raises(ValueError):
        kin.q_lower[0] = 0.0  # read-only


def test_joint_names_map_explicitly_not_by_position(kin):
    assert kin.pin_q_index == tuple(range(7))
    shuffled = ("panda_joint3", "panda_joint7", "panda_joint1", "panda_joint5",
                "panda_joint2", "panda_joint6", "panda_joint4")  # fmt: skip
    kin2 = make_kin(names=shuffled)
    assert kin2.arm_joint_names == shuffled
    assert kin2.pin_q_index == (2, 6, 0, 4, 1, 5, 3)
    perm = [ARM_JOINT_NAMES.index(n) for n in shuffled]
    for q in random_qs(kin, 5, seed=1):
        q2 = q[perm]  # the same physical configuration, in kin2's order
        np.testing.assert_allclose(kin2.camera_pose(q2), kin.camera_pose(q), atol=1e-14)
        np.testing.assert_allclose(kin2.camera_jacobian(q2), kin.camera_jacobian(q)[:, perm])
        np.testing.assert_allclose(kin2.q_lower, kin.q_lower[perm])
        r1 = twist_to_joint_velocities(kin, q, np.array([0.01, 0.02, -0.01, 0.1, 0.0, -0.05]))
        r2 = twist_to_joint_velocities(kin2, q2, np.array([0.01, 0.02, -0.01, 0.1, 0.0, -0.05]))
        np.testing.assert_allclose(r2.qdot, r1.qdot[perm], atol=1e-12)
    assert kin2.q_index("panda_joint1") == 2
    with pytest.raises(ConfigurationError, match="not an arm joint"):
        kin2.q_index("panda_finger_joint1")


def test_bad_construction_raises_specific_errors():
    with pytest.raises(ConfigurationError, match="not in the URDF"):
        make_kin(names=(*ARM_JOINT_NAMES[:6], "panda_joint99"))
    with pytest.raises(ConfigurationError, match="7 arm joints"):
        make_kin(names=ARM_JOINT_NAMES[:6])
    with pytest.raises(ConfigurationError, match="neither arm joints nor locked"):
        PandaKinematics.from_urdf(
            panda_urdf_path(), share_dir(), np.eye(4), ARM_JOINT_NAMES, HAND_LINK,
            {"panda_finger_joint1": 0.0},
        )  # fmt: skip
    with pytest.raises(ConfigurationError, match="outside its URDF limits"):
        PandaKinematics.from_urdf(
            panda_urdf_path(), share_dir(), np.eye(4), ARM_JOINT_NAMES, HAND_LINK,
            {"panda_finger_joint1": 0.5, "panda_finger_joint2": 0.0},
        )  # fmt: skip
    with pytest.raises(ConfigurationError, match="is not a frame"):
        PandaKinematics.from_urdf(
            panda_urdf_path(), share_dir(), np.eye(4), ARM_JOINT_NAMES, "no_such_link", FINGERS
        )
    with pytest.raises(ShapeMismatchError):
        make_kin(T_hand_cam=np.eye(3))
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(InvalidInputError, match="rotation"):
        make_kin(T_hand_cam=bad)


def test_bad_inputs(kin):
    with pytest.raises(ShapeMismatchError):
        kin.camera_pose(np.zeros(9))
    with pytest.raises(NonFiniteError):
        kin.camera_jacobian(np.full(7, np.nan))
    with pytest.raises(ShapeMismatchError):
        twist_to_joint_velocities(kin, kin.q_mid(), np.zeros(3))
    with pytest.raises(InvalidInputError, match="dt"):
        twist_to_joint_velocities(kin, kin.q_mid(), np.zeros(6), dt=0.0)
    with pytest.raises(ConfigurationError):
        DLSConfig(damping=-1.0)
    with pytest.raises(ConfigurationError):
        DLSConfig(velocity_limit_fraction=0.0)
    with pytest.raises(ConfigurationError):
        DLSConfig(posture=(0.0,) * 6)


# ---- camera frame and Jacobian --------------------------------------------------------------


def test_camera_pose_is_hand_pose_times_T_hand_cam(kin):
    model = pin.buildModelFromUrdf(str(panda_urdf_path()))
    data = model.createData()
    hid = model.getFrameId(HAND_LINK)
    for q in random_qs(kin, 5, seed=2):
        qf = np.concatenate([q, [0.02, 0.02]])  # same order as the URDF: checked below
        assert list(model.names)[1:8] == list(ARM_JOINT_NAMES)
        pin.framesForwardKinematics(model, data, qf)
        T_world_hand = data.oMf[hid].homogeneous
        np.testing.assert_allclose(
            kin.camera_pose(q), T_world_hand @ stand_in_T_hand_cam(), atol=1e-14
        )
        np.testing.assert_allclose(kin.hand_pose(q), T_world_hand, atol=1e-14)


def test_T_world_base_moves_the_pose_not_the_local_jacobian(kin):
    T_wb = np.eye(4)
    T_wb[:3, :3] = pin.exp3(np.array([0.1, -0.2, 0.3]))
    T_wb[:3, 3] = [0.4, -0.1, 0.2]
    kin_b = make_kin(T_world_base=T_wb)
    q = random_qs(kin, 1, seed=3)[0]
    np.testing.assert_allclose(kin_b.camera_pose(q), T_wb @ kin.camera_pose(q), atol=1e-14)
    np.testing.assert_allclose(kin_b.camera_jacobian(q), kin.camera_jacobian(q), atol=1e-14)
    T_des = kin_b.camera_pose(random_qs(kin, 1, seed=4)[0])
    q_ik = inverse_kinematics(kin_b, T_des, q)
    assert max(pose_error(kin_b.camera_pose(q_ik), T_des)) < 1e-6


def test_jacobian_matches_finite_difference_twist(kin):
    rng = np.random.default_rng(10)
    worst = 0.0
    for q in random_qs(kin, 20, seed=5):
        qdot = rng.normal(size=7)
        twist = kin.camera_jacobian(q) @ qdot
        fd = fd_camera_twist(kin, q, qdot)
        rel = np.linalg.norm(twist - fd) / np.linalg.norm(fd)
        worst = max(worst, rel)
    assert worst < 1e-6, worst


def test_world_jacobian_is_not_the_camera_twist(kin):
    """Sanity: the WORLD Jacobian fails the very check the LOCAL one passes, and LOCAL is the
    WORLD one mapped by the adjoint of T_cam_world."""
    rng = np.random.default_rng(11)
    for q in random_qs(kin, 5, seed=6):
        qdot = rng.normal(size=7)
        fd = fd_camera_twist(kin, q, qdot)
        Jw = kin.camera_jacobian_world(q)
        assert np.linalg.norm(Jw @ qdot - fd) / np.linalg.norm(fd) > 1e-2
        M_cam_world = pin.SE3(kin.camera_pose(q)).inverse()
        np.testing.assert_allclose(M_cam_world.action @ Jw, kin.camera_jacobian(q), atol=1e-12)


def test_results_do_not_depend_on_call_order(kin):
    qa, qb = random_qs(kin, 2, seed=7)
    Ja = kin.camera_jacobian(qa)
    Ta = kin.camera_pose(qa)
    kin.camera_jacobian(qb)
    kin.camera_pose(qb)
    twist_to_joint_velocities(kin, qb, np.ones(6))
    np.testing.assert_array_equal(kin.camera_jacobian(qa), Ja)
    np.testing.assert_array_equal(kin.camera_pose(qa), Ta)
    Ja[:] = 0.0  # returned arrays are copies: mutating them changes nothing
    assert np.any(kin.camera_jacobian(qa) != 0.0)


# ---- twist → joint velocities ---------------------------------------------------------------


def test_dls_equals_pseudo_inverse_far_from_singularities(kin):
    rng = np.random.default_rng(12)
    cfg = DLSConfig(damping=0.0, joint_limit_gain=0.0)
    n = 0
    for q in random_qs(kin, 20, seed=8, margin=0.2):
        J = kin.camera_jacobian(q)
        if np.linalg.svd(J, compute_uv=False)[-1] < 0.1:
            continue  # keep the "far from singularities" premise
        n += 1
        v = rng.normal(scale=0.05, size=6)
        res = twist_to_joint_velocities(kin, q, v, cfg)
        np.testing.assert_allclose(res.qdot, np.linalg.pinv(J) @ v, atol=1e-12)
        np.testing.assert_allclose(res.achieved_twist, v, atol=1e-12)
        assert res.damping == 0.0 and not res.singular and not res.velocity_saturated
        # damping → 0: the DLS solution converges to the pseudo-inverse one
        for rho, tol in ((1e-2, 1e-2), (1e-4, 1e-6), (1e-6, 1e-10)):
            r = twist_to_joint_velocities(kin, q, v, DLSConfig(damping=rho, joint_limit_gain=0))
            err = np.linalg.norm(r.qdot - res.qdot) / np.linalg.norm(res.qdot)
            assert err < tol, (rho, err)
            assert r.damping == pytest.approx(rho)
    assert n >= 5


def test_damped_formula_and_adaptive_damping(kin):
    """q̇ = Jᵀ(JJᵀ + ρ²I)⁻¹v with ρ² = ρ₀² + (1 − (σ/ε)²)ρ_max² below the threshold ε."""
    q = np.array([0.0, 0.0, 0.0, -0.0698, 0.0, 0.0, 0.0])  # arm stretched: small σ_min
    J = kin.camera_jacobian(q)
    smin = np.linalg.svd(J, compute_uv=False)[-1]
    cfg = DLSConfig(damping=0.01, max_damping=0.1, sigma_threshold=0.1, joint_limit_gain=0.0)
    v = np.array([0.02, -0.01, 0.03, 0.1, 0.2, -0.1])
    res = twist_to_joint_velocities(kin, q, v, cfg)
    rho2 = 0.01**2 + (1 - (smin / 0.1) ** 2) * 0.1**2
    assert res.sigma_min == pytest.approx(smin)
    assert res.singular
    assert res.damping == pytest.approx(np.sqrt(rho2))
    np.testing.assert_allclose(
        res.qdot, J.T @ np.linalg.solve(J @ J.T + rho2 * np.eye(6), v), atol=1e-12
    )
    # damping bounds q̇ where the pseudo-inverse blows up
    assert np.linalg.norm(res.qdot) < np.linalg.norm(np.linalg.pinv(J) @ v)
    # above the threshold: only the constant damping
    far = twist_to_joint_velocities(kin, q, v, DLSConfig(damping=0.01, sigma_threshold=1e-3))
    assert not far.singular and far.damping == pytest.approx(0.01)


def test_velocity_limits_respected_and_direction_kept(kin):
    rng = np.random.default_rng(13)
    for frac in (1.0, 0.3):
        cfg = DLSConfig(velocity_limit_fraction=frac, joint_limit_gain=0.0)
        for q in random_qs(kin, 10, seed=9, margin=0.2):
            v = rng.normal(size=6) * 5.0  # far too fast
            res = twist_to_joint_velocities(kin, q, v, cfg)
            unscaled = twist_to_joint_velocities(kin, q, v * 1e-4, cfg).qdot * 1e4
            assert res.velocity_saturated and 0 < res.velocity_scale < 1
            assert np.all(np.abs(res.qdot) <= frac * kin.v_max * (1 + 1e-12))
            assert np.max(np.abs(res.qdot) / (frac * kin.v_max)) == pytest.approx(1.0)
            # same direction in joint space and hence in task space
            np.testing.assert_allclose(res.qdot, res.velocity_scale * unscaled, rtol=1e-9)
            cos = res.achieved_twist @ v / np.linalg.norm(res.achieved_twist) / np.linalg.norm(v)
            if not res.singular:
                assert cos == pytest.approx(1.0, abs=1e-9)


def test_joint_limit_avoidance_in_null_space(kin):
    q = kin.q_mid().copy()
    i = kin.q_index("panda_joint1")
    q[i] = kin.q_lower[i] + 0.02  # inside the 0.1 rad margin
    v = np.array([0.01, 0.0, 0.0, 0.0, 0.05, 0.0])
    cfg = DLSConfig(joint_limit_margin=0.1, joint_limit_gain=2.0)
    res = twist_to_joint_velocities(kin, q, v, cfg)
    off = twist_to_joint_velocities(kin, q, v, DLSConfig(joint_limit_gain=0.0))
    assert res.near_joint_limit
    # the push does not disturb the camera twist (null space) ...
    np.testing.assert_allclose(res.achieved_twist, v, atol=1e-12)
    # ... and moves joint 1 away from its lower limit compared with no avoidance
    assert res.qdot[i] > off.qdot[i]
    # far from limits: nothing flagged, no change
    mid = twist_to_joint_velocities(kin, kin.q_mid(), v, cfg)
    assert not mid.near_joint_limit


def test_posture_task_stays_in_null_space(kin):
    q = np.array([0.3, -0.3, 0.2, -2.2, 0.1, 1.9, 0.785])  # well conditioned, off mid-range
    v = np.array([0.0, 0.01, 0.0, 0.0, 0.0, 0.1])
    res = twist_to_joint_velocities(kin, q, v, DLSConfig(posture_gain=1.0))
    assert not res.singular and not res.near_joint_limit
    np.testing.assert_allclose(res.achieved_twist, v, atol=1e-12)
    plain = twist_to_joint_velocities(kin, q, v, DLSConfig())
    assert np.linalg.norm(res.qdot - plain.qdot) > 1e-6
    assert (res.qdot - plain.qdot) @ (kin.q_mid() - q) > 0


def test_position_clamp_is_reported_and_keeps_q_within_limits(kin):
    q = kin.q_mid().copy()
    i = kin.q_index("panda_joint4")
    q[i] = kin.q_upper[i] - 1e-4
    dt = 0.01
    J = kin.camera_jacobian(q)
    # a twist that drives joint 4 up at 1 rad/s: the twist produced by q̇ = e_4
    v = J[:, i]
    res = twist_to_joint_velocities(kin, q, v, DLSConfig(joint_limit_gain=0.0), dt=dt)
    assert res.position_clamped and res.near_joint_limit
    q_next = q + res.qdot * dt
    assert np.all(q_next <= kin.q_upper + 1e-15) and np.all(q_next >= kin.q_lower - 1e-15)
    np.testing.assert_allclose(res.achieved_twist, J @ res.qdot)
    assert res.twist_error > 0.1
    no_clamp = twist_to_joint_velocities(
        kin, q, v, DLSConfig(joint_limit_gain=0.0, clamp_position_limits=False), dt=dt
    )
    assert not no_clamp.position_clamped


def test_null_space_motion_never_exceeds_velocity_limits(kin):
    q = np.array([2.8, -1.7, 2.8, -3.0, 2.8, 0.0, 2.8])  # several joints near their limits
    v = np.array([0.3, -0.2, 0.1, 1.0, 0.5, -1.0])
    cfg = DLSConfig(joint_limit_gain=50.0, posture_gain=5.0, velocity_limit_fraction=0.5)
    res = twist_to_joint_velocities(kin, q, v, cfg)
    assert res.near_joint_limit
    assert np.all(np.abs(res.qdot) <= 0.5 * kin.v_max * (1 + 1e-12))
    task = twist_to_joint_velocities(kin, q, v, DLSConfig(velocity_limit_fraction=0.5,
                                                          joint_limit_gain=0.0))  # fmt: skip
    # the null-space part leaves the achieved twist of the task part unchanged
    np.testing.assert_allclose(res.achieved_twist, task.achieved_twist, atol=1e-10)


def test_result_is_frozen(kin):
    res = twist_to_joint_velocities(kin, kin.q_mid(), np.zeros(6))
    with pytest.raises(AttributeError):
        res.sigma_min = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        res.qdot[0] = 1.0
    np.testing.assert_array_equal(res.qdot, np.zeros(7))


# ---- inverse kinematics ---------------------------------------------------------------------


def test_ik_reaches_reachable_poses(kin):
    rng = np.random.default_rng(15)
    for q_target in random_qs(kin, 5, seed=16, margin=0.2):
        T_des = kin.camera_pose(q_target)
        q_init = np.clip(q_target + rng.normal(scale=0.3, size=7), kin.q_lower, kin.q_upper)
        q = inverse_kinematics(kin, T_des, q_init)
        dt, dr = pose_error(kin.camera_pose(q), T_des)
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)
        assert kin.within_limits(q)


def test_ik_start_pose_1mm_1deg_away(kin):
    q_star = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785])
    T_star = kin.camera_pose(q_star)
    T_start = offset_pose(T_star, [1e-3, 0.0, 0.0], [0.0, np.deg2rad(1.0), 0.0])
    dt, dr = pose_error(T_star, T_start)
    assert dt == pytest.approx(1e-3) and dr == pytest.approx(np.deg2rad(1.0))
    q0 = inverse_kinematics(kin, T_start, q_star)
    assert max(pose_error(kin.camera_pose(q0), T_start)) < 1e-6
    assert np.linalg.norm(q0 - q_star) < 0.1  # stays on the same branch as the seed


def test_ik_raises_project_error_on_unreachable_pose(kin):
    T_far = np.eye(4)
    T_far[:3, 3] = [2.0, 0.0, 0.5]  # the Panda reaches ~0.85 m
    with pytest.raises(IKConvergenceError, match="did not reach") as info:
        inverse_kinematics(kin, T_far, kin.q_mid(), restarts=2)
    assert isinstance(info.value, IBVSError)
    assert info.value.residual[0] > 0.5
    assert kin.within_limits(info.value.q_best)


def _reached_from_mid(kin):
    """Camera poses reached by IK from the middle of the joint ranges (the middle itself and
    poses a few cm / degrees from it)."""
    T_mid = kin.camera_pose(kin.q_mid())
    poses = [T_mid] + [
        offset_pose(T_mid, t, np.radians(r))
        for t, r in (([0.03, 0, 0], [0, 5, 0]), ([0, -0.04, 0.02], [8, 0, -5]))
    ]
    for T in poses:
        inverse_kinematics(kin, T, kin.q_mid(), restarts=0)  # reached from q_mid: by construction
    return poses


def test_ik_finds_from_the_joint_limits_a_pose_reached_from_q_mid(kin):
    for T in _reached_from_mid(kin):
        for q_init in (kin.q_lower, kin.q_upper):
            q = inverse_kinematics(kin, T, q_init)
            assert max(pose_error(kin.camera_pose(q), T)) < 1e-6 and kin.within_limits(q)


def test_ik_restarts_differ_from_each_other(kin):
    from itertools import islice

    from controllers.kinematics import ik_starts

    starts = list(islice(ik_starts(kin, kin.q_lower, 6, seed=0), 7))
    assert len(starts) == 7 and np.array_equal(starts[0], kin.q_lower)
    assert len({tuple(q) for q in starts}) == 7  # seeded restarts differ from each other
    assert all(kin.within_limits(q) for q in starts)
    again = list(ik_starts(kin, kin.q_lower, 6, seed=0))
    assert all(np.array_equal(a, b) for a, b in zip(starts, again))  # deterministic
    other = list(ik_starts(kin, kin.q_lower, 6, seed=1))
    assert not np.array_equal(other[2], starts[2])


def test_ik_restarts_are_made_lazily(kin, monkeypatch):
    """restarts=10**9 must not build a billion starts before the first attempt."""
    real = np.random.default_rng
    drawn = []

    class Counting:
        def __init__(self, seed=None):
            self.rng = real(seed)

        def uniform(self, *args, **kw):
            drawn.append(1)
            assert len(drawn) < 1000, "every restart was built before the first attempt"
            return self.rng.uniform(*args, **kw)

    monkeypatch.setattr(np.random, "default_rng", Counting)
    T = _reached_from_mid(kin)[1]
    q = inverse_kinematics(kin, T, kin.q_lower, restarts=10**9)
    assert max(pose_error(kin.camera_pose(q), T)) < 1e-6 and len(drawn) < 10


# ---- MuJoCo cross-checks --------------------------------------------------------------------


def _mujoco_panda_with_site(T_hand_cam: np.ndarray):
    """The same URDF compiled by MuJoCo (geometry stripped: kinematics only), with a site on the
    hand at T_hand_cam. Independent of sim/: checks Pinocchio against a second engine."""
    import xml.etree.ElementTree as ET

    mujoco = pytest.importorskip("mujoco")
    root = ET.parse(panda_urdf_path()).getroot()
    for link in root.iter("link"):
        for el in [*link.findall("visual"), *link.findall("collision")]:
            link.remove(el)
    spec = mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    spec.compiler.fusestatic = False
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(T_hand_cam[:3, :3]).ravel())
    spec.body(HAND_LINK).add_site(name="cam", pos=T_hand_cam[:3, 3], quat=quat)
    model = spec.compile()
    return mujoco, model, mujoco.MjData(model)


def _mj_pose_fn(mujoco, model, data):
    """q (ordered as ARM_JOINT_NAMES) → T_world_site, with fingers at FINGERS (by name)."""
    adr = [model.joint(n).qposadr[0] for n in ARM_JOINT_NAMES]
    fadr = {n: model.joint(n).qposadr[0] for n in FINGERS}
    sid = model.site("cam").id

    def pose(q):
        data.qpos[:] = 0.0
        data.qpos[adr] = q
        for n, a in fadr.items():
            data.qpos[a] = FINGERS[n]
        mujoco.mj_kinematics(model, data)
        T = np.eye(4)
        T[:3, :3] = data.site_xmat[sid].reshape(3, 3)
        T[:3, 3] = data.site_xpos[sid]
        return T

    return pose


def test_pinocchio_matches_mujoco_on_the_same_urdf(kin):
    mujoco, model, data = _mujoco_panda_with_site(stand_in_T_hand_cam())
    mj_pose = _mj_pose_fn(mujoco, model, data)
    rng = np.random.default_rng(17)
    eps = 1e-5
    worst_pose, worst_twist = 0.0, 0.0
    for q in random_qs(kin, 20, seed=18):
        worst_pose = max(worst_pose, np.max(np.abs(mj_pose(q) - kin.camera_pose(q))))
        qdot = rng.normal(size=7)
        Tm, Tp = pin.SE3(mj_pose(q - eps * qdot)), pin.SE3(mj_pose(q + eps * qdot))
        fd = pin.log6(Tm.actInv(Tp)).vector / (2 * eps)
        rel = np.linalg.norm(kin.camera_jacobian(q) @ qdot - fd) / np.linalg.norm(fd)
        worst_twist = max(worst_twist, rel)
    assert worst_pose < 1e-9, worst_pose
    assert worst_twist < 1e-6, worst_twist


def test_pinocchio_matches_the_sim_wrist_camera():
    """The scene's wrist camera (MuJoCo, with sim's T_HAND_CAM) against Pinocchio built from the
    same URDF with the same T_HAND_CAM: pose < 1e-9, J·q̇ vs MuJoCo FD twist < 1e-6 relative."""
    import mujoco

    from controllers.camera import R_MJCAM_CAM
    from sim import scene
    from sim.targets import default_posts_target

    model = scene.build_model(default_posts_target(), scene.default_T_world_target())
    data = mujoco.MjData(model)
    fingers = {n: scene.FINGER_OPENING for n in FINGER_JOINT_NAMES}
    kin = PandaKinematics.from_urdf(
        panda_urdf_path(), share_dir(), scene.T_HAND_CAM, ARM_JOINT_NAMES, HAND_LINK, fingers
    )
    adr = [model.joint(n).qposadr[0] for n in ARM_JOINT_NAMES]  # by name, not by position
    cam = model.camera(scene.WRIST_CAMERA).id

    def mj_T_world_cam(q):
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        T = np.eye(4)
        T[:3, :3] = data.cam_xmat[cam].reshape(3, 3) @ R_MJCAM_CAM  # MuJoCo cam → optical
        T[:3, 3] = data.cam_xpos[cam]
        return T

    rng = np.random.default_rng(19)
    eps = 1e-5
    worst_pose, worst_twist = 0.0, 0.0
    for q in random_qs(kin, 20, seed=20):
        worst_pose = max(worst_pose, np.max(np.abs(mj_T_world_cam(q) - kin.camera_pose(q))))
        qdot = rng.normal(size=7)
        Tm = pin.SE3(mj_T_world_cam(q - eps * qdot))
        Tp = pin.SE3(mj_T_world_cam(q + eps * qdot))
        fd = pin.log6(Tm.actInv(Tp)).vector / (2 * eps)
        rel = np.linalg.norm(kin.camera_jacobian(q) @ qdot - fd) / np.linalg.norm(fd)
        worst_twist = max(worst_twist, rel)
    assert worst_pose < 1e-9, worst_pose
    assert worst_twist < 1e-6, worst_twist


def test_pinocchio_matches_the_sim_world():
    """Through sim.world.World's public API: same joint/velocity limits, same camera pose after
    reset(q), and the DLS q̇ of a small camera twist, stepped in MuJoCo, moves the camera by
    about twist·dt (dynamics: only loosely)."""
    from sim.scene import T_HAND_CAM
    from sim.world import World, WorldConfig

    world = World(WorldConfig())
    kin = PandaKinematics.from_urdf(
        panda_urdf_path(), share_dir(), T_HAND_CAM, world.joint_names, HAND_LINK, FINGERS
    )
    np.testing.assert_array_equal(world.joint_limits[:, 0], kin.q_lower)
    np.testing.assert_array_equal(world.joint_limits[:, 1], kin.q_upper)
    np.testing.assert_array_equal(world.velocity_limits, kin.v_max)
    for q in random_qs(kin, 10, seed=21):
        obs = world.reset(q)
        assert np.max(np.abs(obs.T_world_cam - kin.camera_pose(obs.q))) < 1e-9
    # a slow twist in the optical frame: 1 cm/s along the optical axis + 0.05 rad/s about it
    q0 = world.reset().q
    twist = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.05])
    assert kin.within_limits(q0)
    T0 = world.T_world_cam()
    for _ in range(25):  # 0.5 s, re-solving each period as the loop does
        res = twist_to_joint_velocities(kin, world.q, twist, dt=0.02)
        world.step(res.qdot)
    moved = pin.log6(pin.SE3(T0).actInv(pin.SE3(world.T_world_cam()))).vector / 0.5
    np.testing.assert_allclose(moved, twist, atol=1e-3)  # servo start-up lag ~3e-4
    world.close()
