"""Interaction matrix L(z, s): finite differences, the A/B and D(z)C(s) split, bad input."""

import numpy as np
import pytest

from controllers.camera import project
from controllers.errors import (
    DegenerateLayoutError,
    NonFiniteError,
    NonPositiveDepthError,
    ShapeMismatchError,
    TooFewPointsError,
)
from controllers.interaction import (
    A_matrix,
    B_matrix,
    C_matrix,
    D_matrix,
    interaction_matrix,
    pseudo_inverse,
)
from controllers.lie import invert, se3_exp, transform_points


@pytest.mark.parametrize("seed", range(10))
def test_finite_difference_matches_L_v(seed):
    """ṡ from projecting 3-D points seen by a camera moving with twist v equals L(z, s) v."""
    rng = np.random.default_rng(seed)
    n = 5
    X = np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), rng.uniform(0.5, 1.5, n)])
    v = rng.normal(size=6)
    s0, z0 = project(X)
    L = interaction_matrix(s0, z0)

    def s_at(t):
        # camera pose T_c0_c(t) = exp(t v^) (body twist); points in the moved camera frame
        return project(transform_points(invert(se3_exp(t * v)), X))[0].reshape(-1)

    h = 1e-6
    fd = (s_at(h) - s_at(-h)) / (2 * h)
    analytic = L @ v
    rel = np.linalg.norm(fd - analytic) / np.linalg.norm(analytic)
    assert rel < 1e-6, rel


def test_split_A_B_and_D_C():
    rng = np.random.default_rng(1)
    s = rng.uniform(-0.4, 0.4, (4, 2))
    z = rng.uniform(0.5, 2.0, 4)
    L = interaction_matrix(s, z)
    assert L.shape == (8, 6)
    np.testing.assert_allclose(L[:, :3], A_matrix(s, z))
    np.testing.assert_allclose(L[:, 3:], B_matrix(s))
    np.testing.assert_allclose(A_matrix(s, z), D_matrix(z) @ C_matrix(s))
    # the paper's A_i and B_i for one point
    x, y = s[0]
    np.testing.assert_allclose(L[0:2, :3], np.array([[-1, 0, x], [0, -1, y]]) / z[0])
    np.testing.assert_allclose(
        L[0:2, 3:], np.array([[x * y, -(1 + x * x), y], [1 + y * y, -x * y, -x]])
    )


def test_batched_equals_loop():
    rng = np.random.default_rng(2)
    s = rng.uniform(-0.4, 0.4, (3, 5, 6, 2))
    z = rng.uniform(0.5, 2.0, (3, 5, 6))
    L = interaction_matrix(s, z)
    assert L.shape == (3, 5, 12, 6)
    for a in range(3):
        for b in range(5):
            np.testing.assert_allclose(L[a, b], interaction_matrix(s[a, b], z[a, b]))
    np.testing.assert_allclose(pseudo_inverse(L)[1, 2], np.linalg.pinv(L[1, 2]), atol=1e-12)


def test_bad_input_is_specific():
    s = np.array([[0.1, 0.0], [0.0, 0.1], [-0.1, -0.1]])
    z = np.ones(3)
    with pytest.raises(NonPositiveDepthError):
        interaction_matrix(s, [1.0, 0.0, 1.0])
    with pytest.raises(NonPositiveDepthError):
        interaction_matrix(s, [1.0, -2.0, 1.0])
    with pytest.raises(TooFewPointsError):
        interaction_matrix(s[:2], z[:2])
    with pytest.raises(NonFiniteError):
        interaction_matrix(np.where(s == 0.1, np.nan, s), z)
    with pytest.raises(NonFiniteError):
        interaction_matrix(s, [1.0, np.inf, 1.0])
    with pytest.raises(ShapeMismatchError):
        interaction_matrix(s, np.ones(4))
    with pytest.raises(ShapeMismatchError):
        interaction_matrix(np.ones((3, 3)), z)
    # all errors of bad input are ValueErrors too
    with pytest.raises(ValueError):
        interaction_matrix(s, [1.0, 0.0, 1.0])


def test_degenerate_layouts_are_rejected():
    collinear = np.array([[-0.2, 0.0], [0.0, 0.0], [0.2, 0.0]])
    with pytest.raises(DegenerateLayoutError, match="rank deficient"):
        pseudo_inverse(interaction_matrix(collinear, np.ones(3)))
    coincident = np.full((4, 2), 0.1)
    with pytest.raises(DegenerateLayoutError):
        pseudo_inverse(interaction_matrix(coincident, np.ones(4)))
