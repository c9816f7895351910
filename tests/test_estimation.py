"""Depth estimation from a known motion: triangulation, PnP of s*, bounds, certificate, filter."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers.depth import DepthInput
from controllers.errors import InvalidInputError
from controllers.estimation import (
    CarriedDepths,
    Exploration,
    InverseDepthFilter,
    certify,
    estimate_desired_depths,
)
from controllers.lie import invert, offset_pose, se3_exp, transform_points
from controllers.paper import load_paper_layout
from controllers.stability import closed_loop_eigenvalues

F = 579.4  # px, the paper layout's camera


def exploration(X_star, T_world_star, baseline, sigma_px, rng, views=21, direction=(1, 0, 0)):
    """Views along a straight translation from a start near the desired pose; the camera
    poses are exact (known motion), the pixels noisy."""
    T0 = T_world_star @ offset_pose(np.eye(4), [-0.001, -0.001, -0.001], np.radians([0.5, 1, 1.5]))
    d = np.asarray(direction, float)
    T = np.array(
        [
            T0 @ offset_pose(np.eye(4), baseline * k / (views - 1) * d, [0, 0, 0])
            for k in range(views)
        ]
    )
    Xw = transform_points(T_world_star, X_star)
    P = np.einsum("kji,knj->kni", T[:, :3, :3], Xw[None] - T[:, None, :3, 3])
    m = P[..., :2] / P[..., 2:] + rng.normal(0.0, sigma_px / F, P[..., :2].shape)
    return Exploration(T, m, X_star[:, :2] / X_star[:, 2:], F)


def paper_points():
    lay = load_paper_layout()
    return lay, lay.unstable.points_camera(lay.s_star)


def test_noise_free_estimate_is_exact_and_certified():
    lay, X = paper_points()
    est = estimate_desired_depths(exploration(X, np.eye(4), 0.03, 0.0, np.random.default_rng(0)))
    assert np.allclose(est.z_hat, lay.unstable.z, rtol=1e-9)
    assert est.sigma_px < 1e-6 and np.all(est.bounds < 1e-6)
    assert certify(lay.s_star, est.z_hat, est.bounds).holds


def test_noise_level_comes_from_the_residuals():
    _, X = paper_points()
    for sigma in (0.1, 1.0):
        est = estimate_desired_depths(
            exploration(X, np.eye(4), 0.03, sigma, np.random.default_rng(1))
        )
        assert sigma < est.sigma_px < 1.3 * sigma  # the upper confidence limit, not σ itself


def test_bounds_cover_the_true_depths_and_shrink_with_the_baseline():
    lay, X = paper_points()
    rng = np.random.default_rng(2)
    covered, worst = 0, {}
    for b in (0.01, 0.05):
        for _ in range(60):
            est = estimate_desired_depths(exploration(X, np.eye(4), b, 0.5, rng))
            covered += bool(np.all(np.abs(est.z_hat / lay.unstable.z - 1) <= est.bounds))
            worst.setdefault(b, []).append(est.bounds.max())
    assert covered >= 0.99 * 120
    assert np.median(worst[0.05]) < 0.3 * np.median(worst[0.01])


def test_exploration_input_is_validated():
    with pytest.raises(InvalidInputError):
        Exploration(
            np.eye(4)[None], np.zeros((1, 4, 2)), np.zeros((4, 2)) + 0.1 * np.arange(4)[:, None], F
        )


@st.composite
def worlds(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    n = int(rng.integers(4, 9))
    s = rng.uniform(-0.3, 0.3, (n, 2))
    z = rng.uniform(0.5, 1.2, n)
    X = z[:, None] * np.c_[s, np.ones(n)]
    sigma = draw(st.sampled_from([0.0, 0.1, 0.5, 1.0, 2.0]))
    baseline = draw(st.sampled_from([0.005, 0.02, 0.05]))
    return X, sigma, baseline, rng


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_the_certificate_never_certifies_an_unstable_depth_distribution(world):
    X, sigma, baseline, rng = world
    try:
        exp = exploration(X, np.eye(4), baseline, sigma, rng)
        est = estimate_desired_depths(exp)
    except InvalidInputError:  # a degenerate draw (collinear points, point behind a camera)
        return
    s_star = X[:, :2] / X[:, 2:]
    if certify(s_star, est.z_hat, est.bounds).holds:
        assert closed_loop_eigenvalues(s_star, X[:, 2], est.z_hat)[0].real < 0


def test_carried_points_follow_the_known_motion():
    lay, X = paper_points()
    est = estimate_desired_depths(exploration(X, np.eye(4), 0.03, 0.0, np.random.default_rng(0)))
    src = CarriedDepths.from_estimate(est)
    st0 = src.initial(lay.s_star, lay.unstable.z)
    assert np.allclose(st0.z_hat, lay.unstable.z)
    twist, dt, T = np.array([0.02, -0.01, 0.03, 0.05, -0.02, 0.1]), 0.02, np.eye(4)
    state = st0
    for _ in range(30):
        T = T @ se3_exp(dt * twist)
        state = src.update(state, DepthInput(lay.s_star, lay.unstable.z, twist, dt, 0.0))
    assert np.allclose(state.z_hat, transform_points(invert(T), X)[:, 2], rtol=1e-9)


def test_online_filter_converges_and_its_bounds_cover():
    lay, X = paper_points()
    f = InverseDepthFilter(0.91)
    state = f.initial(lay.s_star, lay.unstable.z)
    T, dt = np.eye(4), 0.02
    twist = np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])
    applied = np.zeros(6)
    for _ in range(60):
        P = transform_points(invert(T), X)
        s = P[:, :2] / P[:, 2:]
        state = f.update(state, DepthInput(s, P[:, 2], applied, dt, 0.0))
        T, applied = T @ se3_exp(dt * twist), twist
    P = transform_points(invert(T @ se3_exp(-dt * twist)), X)
    err = np.abs(state.z_hat / P[:, 2] - 1)
    assert err.max() < 2e-3
    assert np.all(err <= state.memo.bounds)
    assert state.memo.certificate is not None and state.memo.certificate.holds


def test_tables_script_pieces_hold_their_numbers():
    from scenarios.experiments.estimation_tables import (
        coverage_table,
        error_lines,
        error_table,
        margin_table,
    )

    a = margin_table(6)["rows"]
    assert np.all(a[:, 1] >= 1.0) and np.all(a[:, 2] <= 1.0)  # upper ≥ lower ≥ paper
    assert all(v[0] >= 0.9 for v in coverage_table(10).values())
    err = error_table(1)
    assert err[(0.0, 0.05)][0] < 1e-9 and err[(1.0, 0.01)][0] > err[(1.0, 0.1)][0]
    assert error_lines(err)[2].startswith("| σ (px) | 10 mm")
