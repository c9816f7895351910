"""Tests of the free-flying camera simulator (scenarios/free_camera.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.camera import Intrinsics
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.lie import se3_exp, se3_exp_batch, so3_log, so3_log_batch
from controllers.outcome import Outcome, OutcomeCriteria
from scenarios.paper.free_camera import (
    FreeCameraConfig,
    FreeCameraScene,
    initial_pose,
    simulate,
    simulate_batch,
)

K = Intrinsics.from_fovy(45.0, 640, 480)
S = np.array([[0.2, 0.15], [0.25, -0.14], [-0.3, -0.2], [-0.25, 0.22], [-0.05, -0.07], [0, 0.01]])
Z = np.array([0.91, 0.83, 0.87, 0.86, 0.91, 0.89])
X = Z[:, None] * np.c_[S, np.ones(6)]
T0 = initial_pose(np.full(3, -1e-3), np.radians([0.48, 0.96, 1.44]))
CRIT = OutcomeCriteria(max_iterations=400)


def test_exact_depth_converges_exponentially():
    scene = FreeCameraScene(X, Z, K, 640, 480)
    run = simulate(scene, T0, FreeCameraConfig(lam=1.0, dt=0.2, criteria=CRIT))
    assert run.outcome is Outcome.CONVERGED
    # ẑ = z: Q = −I, the error shrinks by ≈ (1 − λΔt) per iteration near the goal
    fe = run.feature_error_px
    ratio = fe[21] / fe[20]
    assert ratio == pytest.approx(0.8, abs=0.02)
    assert np.linalg.norm(run.translation[-1]) < CRIT.translation_tol


def test_records_are_consistent():
    scene = FreeCameraScene(X, np.full(6, 0.88), K, 640, 480)
    run = simulate(scene, T0, FreeCameraConfig(lam=1.0, dt=0.2, criteria=CRIT))
    n = run.iterations
    assert run.s.shape == (n, 6, 2) and run.v.shape == (n, 6) and run.thetau.shape == (n, 3)
    np.testing.assert_allclose(run.v, -1.0 * run.e)
    np.testing.assert_allclose(run.translation[0], T0[:3, 3])
    np.testing.assert_allclose(run.thetau[0], np.radians([0.48, 0.96, 1.44]), atol=1e-12)
    # iteration 1 is iteration 0 moved by exp(Δt v_0)
    T1 = T0 @ se3_exp(0.2 * run.v[0])
    np.testing.assert_allclose(run.translation[1], T1[:3, 3], atol=1e-15)


def test_noise_is_seeded():
    scene = FreeCameraScene(X, np.full(6, 0.88), K, 640, 480)
    cfg = FreeCameraConfig(lam=1.0, dt=0.2, noise_px=1.0, seed=7, criteria=CRIT)
    a, b = simulate(scene, T0, cfg), simulate(scene, T0, cfg)
    np.testing.assert_array_equal(a.feature_error_px, b.feature_error_px)
    c = simulate(scene, T0, FreeCameraConfig(lam=1.0, dt=0.2, noise_px=1.0, seed=8, criteria=CRIT))
    assert not np.array_equal(a.feature_error_px[:50], c.feature_error_px[:50])


def test_features_lost_when_leaving_image():
    # a camera 0.5 m to the side: the points are out of the image at once
    scene = FreeCameraScene(X, Z, K, 640, 480)
    T = np.eye(4)
    T[0, 3] = 0.5
    run = simulate(scene, T, FreeCameraConfig(criteria=CRIT))
    assert run.outcome is Outcome.FEATURES_LOST and run.outcome_iteration == 0


def test_batch_matches_single_runs():
    rng = np.random.default_rng(3)
    zh = 0.88 * (1 + rng.uniform(-0.08, 0.08, (8, 6)))
    cfg = FreeCameraConfig(lam=1.0, dt=0.2, criteria=CRIT)
    res = simulate_batch(X, zh, T0, K, 640, 480, cfg, keep_series=True)
    for b in range(8):
        run = simulate(FreeCameraScene(X, zh[b], K, 640, 480), T0, cfg)
        assert res.outcomes[b] is run.outcome
        assert res.outcome_iteration[b] == run.outcome_iteration
        m = run.iterations
        np.testing.assert_allclose(res.feature_error_px[b, :m], run.feature_error_px, rtol=1e-9)


def test_batch_lie_helpers_match_lie():
    rng = np.random.default_rng(0)
    xi = rng.normal(0, 1, (20, 6))
    xi[0, 3:] = 0.0
    Tb = se3_exp_batch(xi)
    for i in range(20):
        np.testing.assert_allclose(Tb[i], se3_exp(xi[i]), atol=1e-12)
        np.testing.assert_allclose(so3_log_batch(Tb[i, :3, :3]), so3_log(Tb[i, :3, :3]), atol=1e-9)
    Rpi = se3_exp(np.r_[0, 0, 0, np.pi - 1e-6, 0, 0])[:3, :3]
    np.testing.assert_allclose(so3_log_batch(Rpi[None])[0], so3_log(Rpi), atol=1e-6)


def test_bad_inputs():
    with pytest.raises(NonPositiveDepthError):
        FreeCameraScene(X * np.r_[1, 1, -1], Z, K, 640, 480)
    with pytest.raises(ShapeMismatchError):
        FreeCameraScene(X[:, :2], Z, K, 640, 480)
    with pytest.raises(InvalidInputError):
        FreeCameraConfig(dt=0.0)
    with pytest.raises(InvalidInputError):
        FreeCameraConfig(noise_px=-1.0)
    with pytest.raises(ShapeMismatchError):
        simulate(FreeCameraScene(X, Z, K, 640, 480), np.eye(3), FreeCameraConfig())
