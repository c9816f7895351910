"""Tests of the free-flying camera through the one runner (scenarios.core.runner.run on a
``world = "free_camera"`` scenario) and of its batch twin (controllers.batch.servo_batch with
the settings scenarios.paper.common reads from the same scenario)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controllers.batch import servo_batch
from controllers.depth import ExactDepth, ExplicitDepth
from controllers.errors import (
    ConfigurationError,
    InvalidInputError,
    NonPositiveDepthError,
    ShapeMismatchError,
)
from controllers.ibvs import ConstantGain, TwistLimit
from controllers.lie import offset_pose, se3_exp, se3_exp_batch, so3_log, so3_log_batch
from controllers.outcome import Outcome, OutcomeCriteria
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario import Scenario
from scenarios.paper import common as pc
from sim.scene import CameraConfig

CAMERA = CameraConfig(width=640, height=480, fovy_deg=45.0)
S = np.array([[0.2, 0.15], [0.25, -0.14], [-0.3, -0.2], [-0.25, 0.22], [-0.05, -0.07], [0, 0.01]])
Z = np.array([0.91, 0.83, 0.87, 0.86, 0.91, 0.89])
X = Z[:, None] * np.c_[S, np.ones(6)]
T_START, R_START = (-1e-3, -1e-3, -1e-3), tuple(np.radians([0.48, 0.96, 1.44]))
T0 = offset_pose(np.eye(4), T_START, R_START)  # the start in the desired camera frame
CRIT = OutcomeCriteria(max_iterations=400)


def scenario(depth=None, points=X, **fields) -> Scenario:
    """The test problem on the free camera: λ = 1 s⁻¹, Δt = 0.2 s, no saturation, 400 steps."""
    kw = dict(
        world="free_camera",
        features="ideal",
        camera=CAMERA,
        gain=ConstantGain(1.0),
        control_period=0.2,
        limit=TwistLimit(math.inf, math.inf),
        initial_translation=T_START,
        initial_rotation=R_START,
        criteria=CRIT,
        steps=CRIT.max_iterations,
    )
    kw.update(fields)
    return Scenario.from_points("free_test", points, ExactDepth() if depth is None else depth, **kw)


def test_exact_depth_converges_exponentially():
    res = run(scenario(), RunOptions())
    assert res.outcome is Outcome.CONVERGED
    # ẑ = z: Q = −I, the error shrinks by ≈ (1 − λΔt) per iteration near the goal
    fe = res.trace.feature_error_px
    assert fe[21] / fe[20] == pytest.approx(0.8, abs=0.02)
    assert np.linalg.norm(res.trace.translation_error[-1]) < CRIT.translation_tol


def test_records_are_consistent():
    res = run(scenario(ExplicitDepth((0.88,) * 6)), RunOptions())
    tr = res.trace
    n = res.iterations
    assert tr.pixels.shape == (n, 6, 2) and tr.twist.shape == (n, 6)
    assert tr.rotation_error.shape == (n, 3) and tr.task_error.shape == (n, 6)
    np.testing.assert_allclose(tr.twist, -1.0 * tr.task_error)
    np.testing.assert_allclose(tr.translation_error[0], T_START, atol=1e-12)
    np.testing.assert_allclose(tr.rotation_error[0], R_START, atol=1e-12)
    # iteration 1 is iteration 0 moved by exp(Δt v_0) (body twist, desired camera frame)
    T1 = T0 @ se3_exp(0.2 * tr.twist[0])
    np.testing.assert_allclose(tr.translation_error[1], T1[:3, 3], atol=1e-12)


def test_noise_is_seeded():
    scn = scenario(ExplicitDepth((0.88,) * 6), noise_px=1.0)
    a, b = run(scn, RunOptions(seed=7)), run(scn, RunOptions(seed=7))
    np.testing.assert_array_equal(a.trace.feature_error_px, b.trace.feature_error_px)
    c = run(scn, RunOptions(seed=8))
    assert not np.array_equal(a.trace.feature_error_px[:50], c.trace.feature_error_px[:50])


def test_features_lost_when_leaving_image():
    # a camera 0.5 m to the side: the points are out of the image at once
    res = run(scenario(initial_translation=(0.5, 0, 0), initial_rotation=(0, 0, 0)), RunOptions())
    assert res.outcome is Outcome.FEATURES_LOST and res.outcome_iteration == 0


@pytest.mark.parametrize(
    "factors, noise_px",
    [((1.0, 1.0, 1.0, 1.0), 0.0), ((1.05, 0.95, 1.02, 0.98), 0.0), ((1.0, 1.0, 1.0, 1.0), 0.5)],
)
def test_batch_with_the_scenario_settings_matches_the_runner(factors, noise_px):
    """servo_batch with pc.batch_problem / pc.batch_settings of a scenario runs what the
    runner runs: same outcomes, iterations and errors (K̂ from the factors; run b draws its
    noise from the seed the runner is given)."""
    rng = np.random.default_rng(3)
    zh = 0.88 * (1 + rng.uniform(-0.08, 0.08, (8, 6)))
    # a cap long enough for the slowest predicted mode of these ±8 % errors to be decided
    base = scenario(ExplicitDepth(tuple(zh[0])), intrinsics_factors=factors, steps=4000)
    Xd, z0, T0d = pc.batch_problem(base)
    np.testing.assert_allclose(Xd, X, atol=1e-12)
    np.testing.assert_allclose(z0, zh[0])
    np.testing.assert_allclose(T0d, T0, atol=1e-15)
    seeds = 10 + np.arange(8)
    res = servo_batch(
        Xd, zh, T0d, **pc.batch_settings(base), noise_px=noise_px, seeds=seeds, keep_series=True
    )
    for b in range(8):
        one = run(
            replace(base, depth=ExplicitDepth(tuple(zh[b])), noise_px=noise_px),
            RunOptions(seed=int(seeds[b])),
        )
        assert res.outcomes[b] is one.outcome
        assert res.outcome_iteration[b] == one.outcome_iteration
        assert res.horizon[b] == one.result.state.horizon
        assert res.observed_rate[b] == pytest.approx(
            one.result.state.observed_rate, rel=1e-6, nan_ok=True
        )
        m = one.iterations
        fe = one.trace.feature_error_px
        np.testing.assert_allclose(res.feature_error_px[b, :m], fe, rtol=1e-8, atol=1e-12)
    # noise-free, the ±8 % depth errors converge; σ = 0.5 px keeps ‖p − p*‖ above 0.5 px
    assert all(
        o is (Outcome.ITERATION_CAP if noise_px else Outcome.CONVERGED) for o in res.outcomes
    )


def test_batch_settings_refuse_what_the_batch_cannot_run():
    with pytest.raises(ConfigurationError, match="saturation"):
        pc.batch_settings(scenario(limit=TwistLimit(0.25, 0.6)))
    with pytest.raises(ConfigurationError, match="hold_to_end"):
        pc.batch_settings(scenario(hold_convergence=True))
    with pytest.raises(ConfigurationError, match="constant gain"):
        from controllers.ibvs import AdaptiveGain

        pc.batch_settings(scenario(gain=AdaptiveGain(lambda_0=2.0, lambda_inf=1.0, slope=1.0)))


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
    with pytest.raises(InvalidInputError, match="in front"):
        scenario(points=X * np.r_[1, 1, -1])
    with pytest.raises(ShapeMismatchError):
        scenario(points=X[:, :2])
    with pytest.raises(ConfigurationError, match="control_period"):
        scenario(control_period=0.0)
    with pytest.raises(InvalidInputError, match="noise"):
        scenario(noise_px=-1.0)
    settings = pc.batch_settings(scenario())
    with pytest.raises(InvalidInputError):
        servo_batch(X, Z, T0, **{**settings, "dt": 0.0})
    with pytest.raises(InvalidInputError, match="seeds"):
        servo_batch(X, Z, T0, **settings, noise_px=1.0)
    with pytest.raises(NonPositiveDepthError):
        servo_batch(X * np.r_[1, 1, -1], Z, T0, **settings)
