"""Tests of the Fig. 2 δ-regions (section III-A.2): blocks P_i, the linear form of F(δ), the
Bauer–Fike polygon inside the exact region, the rank bound Σ_{i≠j} μ_i ≥ 1, the search."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.errors import InvalidInputError, ShapeMismatchError
from controllers.maps import delta_region_exact, delta_region_linear, sufficient_blocks
from controllers.stability import sufficient_mu
from scenarios.paper import fig2_sufficient_regions as f2


def _layout(rng, n):
    s = rng.uniform(-0.4, 0.4, (n, 2))
    return s, np.exp(rng.uniform(-0.5, 0.5, n))


def test_blocks_sum_to_identity_and_give_mu():
    rng = np.random.default_rng(0)
    for n in (3, 4, 6):
        s, zh = _layout(rng, n)
        P = sufficient_blocks(s, zh)
        np.testing.assert_allclose(P.sum(0), np.eye(3), atol=1e-9)
        np.testing.assert_allclose(
            np.linalg.norm(P, 2, axis=(1, 2)), sufficient_mu(s, zh), rtol=1e-9
        )


def test_linear_form_matches_delta_region_exact():
    rng = np.random.default_rng(1)
    s, zh = _layout(rng, 4)
    mu = sufficient_mu(s, zh)
    j = int(np.argmax(mu))
    D = rng.uniform(-1.5, 1.5, (400, 3)) / np.delete(mu, j)
    a = delta_region_linear(s, zh, j, D)
    b = delta_region_exact(s, zh, j, D)
    np.testing.assert_array_equal(a, b)
    assert 0 < a.mean() < 1


def test_sufficient_polygon_is_inside_exact_region_and_rank_bound():
    rng = np.random.default_rng(2)
    for _ in range(20):
        n = int(rng.integers(3, 6))
        s, zh = _layout(rng, n)
        mu = sufficient_mu(s, zh)
        j = int(np.argmax(mu))
        mo = np.delete(mu, j)
        assert mo.sum() >= 1.0 - 1e-9  # rank(P_j) ≤ 2 ⇒ Σ_{i≠j} μ_i ≥ ‖I − P_j‖ ≥ 1
        # random points of the polytope Σ μ_i|δ_i| < 1 (and on 0.999 of its boundary)
        d = rng.normal(size=(300, n - 1))
        d = d / (np.abs(d) @ mo)[:, None] * rng.uniform(0, 0.999, (300, 1))
        assert delta_region_linear(s, zh, j, d, physical=False).all()


def test_paper_mu_violate_rank_bound():
    assert sum(f2.PAPER_MU_3) < 1 and sum(f2.PAPER_MU_4) < 1
    b = f2.bound_check(n_samples=200, seed=3)
    assert b["n3"]["min_sum_mu_others"] >= 1.0 and b["n4"]["min_sum_mu_others"] >= 1.0


def test_search_is_seeded_and_reaches_reciprocals():
    a = f2.search_layouts(seed=5, restarts=2, iters=200)
    b = f2.search_layouts(seed=5, restarts=2, iters=200)
    np.testing.assert_array_equal(a["layout3"].pixels, b["layout3"].pixels)
    assert a["mismatch3"] == b["mismatch3"]
    mo = np.sort(f2.mu_others(a["layout3"]))
    np.testing.assert_allclose(mo, np.sort(1 / np.array(f2.PAPER_MU_3)), rtol=0.05)


def test_region_2d_sufficient_area_matches_formula():
    r = f2.region_2d(f2.Layout("h", f2.HAND_PIXELS[:3], f2.HAND_ZHAT[:3]), res=201)
    assert r["sufficient_inside_exact"] and r["linear_agrees"] and r["bounded"]
    assert r["area_sufficient"] == pytest.approx(r["area_sufficient_formula"], rel=0.05)
    assert r["area_ratio"] > 1


def test_bad_inputs():
    s, zh = _layout(np.random.default_rng(4), 3)
    with pytest.raises(ShapeMismatchError):
        delta_region_linear(s, zh, 0, np.zeros((5, 3)))
    with pytest.raises(InvalidInputError):
        delta_region_linear(s, zh, 7, np.zeros((5, 2)))
    with pytest.raises(ShapeMismatchError):
        sufficient_blocks(s[None], zh[None])
