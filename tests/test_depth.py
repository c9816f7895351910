"""Assumed depth distributions."""

import math

import numpy as np
import pytest

from controllers.depth import (
    ConstantDepth,
    DepthDistribution,
    ExactDepth,
    ExplicitDepth,
    MeanDepth,
    PerturbedDepth,
    PlanarDepth,
    ScaledDepth,
    planar_depths,
    plane_normal,
)
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError

S = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
Z = np.array([0.9, 0.8, 1.0, 1.1])


def test_each_distribution():
    np.testing.assert_allclose(ExactDepth().assumed_depths(S, Z), Z)
    np.testing.assert_allclose(ConstantDepth(0.88).assumed_depths(S, Z), 0.88)
    np.testing.assert_allclose(MeanDepth().assumed_depths(S, Z), Z.mean())
    np.testing.assert_allclose(ScaledDepth(2.0).assumed_depths(S, Z), 2 * Z)
    np.testing.assert_allclose(ExplicitDepth((1, 2, 3, 4)).assumed_depths(S, Z), [1, 2, 3, 4])
    p = PerturbedDepth.draw(4, 0.1, seed=7)
    zh = p.assumed_depths(S, Z)
    assert np.all(np.abs(zh / Z - 1) <= 0.1) and not np.allclose(zh, Z)
    assert p == PerturbedDepth.draw(4, 0.1, seed=7)  # deterministic under the seed
    for d in (ExactDepth(), ConstantDepth(1.0), MeanDepth(), ScaledDepth(1.0), p):
        assert isinstance(d, DepthDistribution) and d.describe()


def test_planar_depths_recover_a_true_plane():
    n = plane_normal(0.0, math.pi / 6)
    np.testing.assert_allclose(n, [0.5, 0.0, math.sqrt(3) / 2])
    z = planar_depths(S, n, 0.9)
    X = np.column_stack([S * z[:, None], z])  # back-projected points lie on the plane
    np.testing.assert_allclose(X @ n, 0.9)
    np.testing.assert_allclose(PlanarDepth(0.0, math.pi / 6, 0.9).assumed_depths(S, Z), z)
    # batched over normals
    normals = plane_normal(np.zeros((2, 3)), np.full((2, 3), 0.3))
    assert planar_depths(S, normals, 1.0).shape == (2, 3, 4)


def test_bad_input():
    with pytest.raises(NonPositiveDepthError):
        ConstantDepth(0.0)
    with pytest.raises(InvalidInputError):
        ScaledDepth(-1.0)
    with pytest.raises(NonPositiveDepthError, match="behind the camera"):
        PlanarDepth(0.0, math.radians(89.9)).assumed_depths(
            np.array([[-5.0, 0], [0, 1], [1, 0]]), Z[:3]
        )
    with pytest.raises(ShapeMismatchError):
        PerturbedDepth.draw(3, 0.1, 0).assumed_depths(S, Z)
    with pytest.raises(NonPositiveDepthError):
        ExplicitDepth((1.0, -1.0, 1.0))
    with pytest.raises(NonPositiveDepthError):
        ExactDepth().assumed_depths(S, [1, 1, 0, 1])
