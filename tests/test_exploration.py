"""The exploration phase of certify-then-servo (controllers/exploration.py) on the free camera:
the paper layout's unstable guess, a known translation, the certificate, the way back."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.depth import ExplicitDepth
from controllers.estimation import ExplorationPlan
from controllers.exploration import certified_source, explore, known_pose, measured_twist
from controllers.ibvs import InteractionChoice, LawConfig
from controllers.lie import offset_pose, se3_exp
from controllers.outcome import OutcomeCriteria, OutcomeRule
from controllers.paper import load_paper_layout
from controllers.sensors import IdealSensor, with_noise
from controllers.servo import prepare, servo
from controllers.stability import closed_loop_eigenvalues
from sim.free_camera import FreeCamera


def paper_setup(noise_px: float = 0.0):
    lay = load_paper_layout()
    case = lay.case("unstable")
    w, h, _ = lay.image
    rig = FreeCamera(case.points_camera(lay.s_star), lay.intrinsics, w, h, 0.02)
    sensor = with_noise(IdealSensor(), noise_px)
    T0 = offset_pose(np.eye(4), np.full(3, -1e-3), np.radians([0.48, 0.96, 1.44]))
    rule = OutcomeRule(OutcomeCriteria(max_iterations=400, max_translation=0.3))
    guess = ExplicitDepth(tuple(case.z_hat))
    setup = prepare(rig, sensor, guess, LawConfig("desired", 5.0), rule, np.eye(4), T0)
    return rig, sensor, setup


def test_noise_free_exploration_certifies_goes_back_and_the_servo_converges():
    rig, sensor, setup = paper_setup()
    assert not setup.prediction.stable  # the paper's 8 % guess
    seen = []
    ex = explore(rig, sensor, setup, ExplorationPlan(), np.random.default_rng(0), seen.append)
    assert ex.certified and ex.final.certificate.holds
    np.testing.assert_allclose(ex.final.z_hat, setup.z_star, rtol=1e-9)  # exact triangulation
    # every period is observed: k + 1 views out, k periods back
    k = ex.certified_view
    assert ex.steps == 2 * k + 1 == len(seen)
    assert [s.step for s in seen] == list(range(ex.steps))
    assert [s.phase for s in seen] == ["explore"] * (k + 1) + ["return"] * k
    assert seen[k].check is ex.final and np.allclose(seen[-1].twist, 0)
    # back where the scenario starts
    np.testing.assert_allclose(ex.frame.T_world_cam, setup.T_world_cam_start, atol=1e-12)
    depth = certified_source(InteractionChoice.DESIRED, ex, known_pose(rig, ex.frame))
    s2 = prepare(
        rig, sensor, depth, LawConfig("desired", 5.0), setup.rule, np.eye(4), ex.frame.T_world_cam
    )
    assert s2.prediction.stable
    assert closed_loop_eigenvalues(s2.s_hat_star, s2.z_star, s2.z_hat_star)[0].real < 0
    assert servo(rig, sensor, s2).outcome.value == "converged"


def test_too_little_motion_for_the_noise_is_refused():
    rig, sensor, setup = paper_setup(noise_px=2.0)
    plan = ExplorationPlan(max_motion_m=0.005)
    ex = explore(rig, sensor, setup, plan, np.random.default_rng(0))
    assert not ex.certified and ex.certified_view is None
    assert "not certified within the allowed motion (5 mm)" in ex.reason
    assert all(not c.certificate.holds for c in ex.checks)


def test_measured_twist_inverts_the_exponential_to_first_order():
    xi = np.array([0.01, -0.02, 0.03, 0.002, -0.001, 0.003])
    T1 = se3_exp(xi * 0.02)
    v = measured_twist(np.eye(4), T1, 0.02)
    np.testing.assert_allclose(v[3:], xi[3:], rtol=1e-9)
    assert v[:3] == pytest.approx(xi[:3], rel=1e-3)


def test_the_online_servo_uses_the_certified_estimate_carried_by_the_known_motion():
    """The on-line filter certifies during the exploration; the servo's ẑ(t) is that certified
    estimate carried by the measured motion (not the filter updated in closed loop, which drifts
    out of its bound on the rendered Panda): it stays within the certified bounds all along."""
    from controllers.exploration import CarriedCertified

    rig, sensor, setup = paper_setup()
    plan = ExplorationPlan(method="online", max_motion_m=0.15)
    ex = explore(rig, sensor, setup, plan, np.random.default_rng(0))
    assert ex.certified and ex.certified_pose is not None and ex.certified_points is not None
    depth = certified_source(InteractionChoice.CURRENT, ex, known_pose(rig, ex.frame))
    assert isinstance(depth, CarriedCertified)
    law = LawConfig("current", 5.0)
    s2 = prepare(rig, sensor, depth, law, setup.rule, np.eye(4), ex.frame.T_world_cam)
    np.testing.assert_allclose(s2.z_hat_star, ex.estimate.z_hat)  # ẑ* is the certified ẑ
    res = servo(rig, sensor, s2)
    assert res.outcome.value == "converged"
    rel = np.abs(res.trace.z_hat / res.trace.depths - 1)
    assert np.all(rel <= ex.final.bounds[None, :]), rel.max(axis=0)
