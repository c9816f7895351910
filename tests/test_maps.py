"""Tests of the planar stability maps and δ-regions (controllers/maps.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.depth import plane_normal
from controllers.errors import InvalidInputError, NonPositiveDepthError, ShapeMismatchError
from controllers.maps import (
    DISCARDED,
    delta_region_exact,
    planar_stability_map,
    planar_stability_map_loop,
)
from controllers.stability import closed_loop_eigenvalues

K = np.array([[500.0, 0, 250], [0, 500.0, 250], [0, 0, 1]])
P = np.array([[120, 100], [380, 150], [220, 260], [240, 170], [330, 230.0]])
N = plane_normal(0.0, math.pi / 6)
G = np.radians(np.linspace(-89, 89, 15))


def test_vectorized_matches_loop_cell_for_cell():
    a = planar_stability_map(P, K, N, 1.0, G, G)
    b = planar_stability_map_loop(P, K, N, 1.0, G, G)
    np.testing.assert_array_equal(a, b)
    assert set(np.unique(a)) == {0, 1, 2}  # the small grid exercises every class


def test_d_hat_does_not_matter():
    a = planar_stability_map(P, K, N, 1.0, G, G)
    for dh in (0.1, 3.0, 47.0):
        np.testing.assert_array_equal(a, planar_stability_map(P, K, N, 1.0, G, G, d_hat=dh))
    np.testing.assert_array_equal(a, planar_stability_map(P, K, N, 2.5, G, G))


def test_true_normal_is_stable_and_discarded_means_negative_depth():
    th, ph = np.array([0.0, 0.0]), np.array([math.pi / 6, math.radians(89.0)])
    g = planar_stability_map(P, K, N, 1.0, th, ph)
    assert g[0, 0] == 0
    s = np.linalg.solve(K, np.c_[P, np.ones(len(P))].T).T
    nh = plane_normal(0.0, math.radians(89.0))
    assert (g[0, 1] == DISCARDED) == bool(np.any(s @ nh <= 0))


def test_delta_region_matches_eigenvalues():
    rng = np.random.default_rng(0)
    s = np.array([[0.2, 0.15], [-0.25, 0.1], [0.05, -0.2], [0.1, 0.05]])
    zh = np.full(4, 1.0)
    deltas = rng.uniform(-0.6, 0.6, (200, 3))
    ex = delta_region_exact(s, zh, 0, deltas)
    for dl, st in zip(deltas, ex):
        psi = np.insert(1 + dl, 0, 1.0)
        eig = closed_loop_eigenvalues(s, zh / psi, zh)
        assert st == bool(eig.real.max() < 0)
    assert 0 < ex.mean() < 1


def test_bad_inputs():
    with pytest.raises(InvalidInputError):
        planar_stability_map(P, K, np.array([1.0, 1, 1]), 1.0, G, G)
    with pytest.raises(ShapeMismatchError):
        planar_stability_map(P, K, N, 1.0, G[:, None], G)
    with pytest.raises(NonPositiveDepthError):
        planar_stability_map(P, K, plane_normal(0.0, math.radians(89.9)), 1.0, G, G)


def test_closed_form_terms_match_q11_matrix():
    from controllers.camera import pixels_to_normalized
    from controllers.depth import planar_depths
    from controllers.maps import planar_q11_terms
    from controllers.stability import q11_matrix

    rng = np.random.default_rng(0)
    for k in (3, 5, 16):
        px = rng.uniform(20, 480, (k, 2))
        s = pixels_to_normalized(px, K)
        z = planar_depths(s, N, 1.0)
        nh = plane_normal(rng.uniform(-1.5, 1.5, 50), rng.uniform(-0.6, 0.6, 50))
        for dh in (0.5, 2.0):
            S, T = planar_q11_terms(s, z, nh, dh)
            q = -np.linalg.solve(np.moveaxis(S, -1, 0), np.moveaxis(T, -1, 0))
            np.testing.assert_allclose(
                q, q11_matrix(s, z, planar_depths(s, nh, dh)), rtol=1e-6, atol=1e-8
            )


def test_vectorized_matches_loop_16_points_across_chunks(monkeypatch):
    import controllers.maps as maps

    monkeypatch.setattr(maps, "_CHUNK", 37)  # several chunks, a ragged last one
    rng = np.random.default_rng(1)
    px = rng.uniform(20, 480, (16, 2))
    g = np.radians(np.linspace(-89, 89, 13))
    a = planar_stability_map(px, K, N, 1.0, g, g)
    np.testing.assert_array_equal(a, planar_stability_map_loop(px, K, N, 1.0, g, g))
    assert {0, 1} <= set(np.unique(a))
