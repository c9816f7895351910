"""The robustness margin interval: certified lower bound, witnessed upper bound."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers.errors import ShapeMismatchError
from controllers.margin import paper_box_bound, point_terms, robustness_margin, vertex_signs
from controllers.paper import load_paper_layout
from controllers.stability import closed_loop_eigenvalues, q11_matrix, routh_hurwitz_stable

SETTINGS = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def layouts(draw, n_min=4, n_max=8):
    seed = draw(st.integers(0, 2**31 - 1))
    n = draw(st.integers(n_min, n_max))
    rng = np.random.default_rng(seed)
    s = rng.uniform(-0.35, 0.35, (n, 2))
    z_hat = rng.uniform(0.4, 1.6, n)
    return s, z_hat, rng


def _unstable(s, z_hat, z):
    return not bool(routh_hurwitz_stable(q11_matrix(s, z, z_hat)))


def test_point_terms_rebuild_q11_and_sum_to_identity():
    lay = load_paper_layout()
    z_hat = lay.unstable.z_hat
    M = point_terms(lay.s_star, z_hat)
    assert np.allclose(M.sum(axis=0), np.eye(3), atol=1e-10)
    gamma = z_hat / lay.unstable.z
    Q = q11_matrix(lay.s_star, lay.unstable.z, z_hat)
    assert np.allclose(Q, -np.einsum("i,iab->ab", gamma, M), atol=1e-10)


def test_paper_layout_interval_and_the_unstable_case_is_outside_it():
    lay = load_paper_layout()
    m = robustness_margin(lay.s_star, lay.unstable.z_hat)
    # our certified bound is tighter than the paper's box bound and nearly exact here
    assert m.paper < m.lower <= m.upper
    assert m.lower > 2.0 * m.paper
    assert m.ratio < 1.01
    # the 8 % case: its true ratios leave the certified box (and are unstable)
    gamma = lay.unstable.z_hat / lay.unstable.z
    assert np.abs(gamma - 1).max() > m.lower
    assert closed_loop_eigenvalues(lay.s_star, lay.unstable.z, lay.unstable.z_hat)[0].real > 0


def test_paper_bound_is_the_sufficient_condition_over_the_box():
    lay = load_paper_layout()
    rho = paper_box_bound(lay.s_star, lay.stable.z_hat)
    # worst case of eq. 11 over the box: γ_j = 1 − ρ, the others 1 + ρ → Σ μ_i |δ_i| → 1
    from controllers.stability import sufficient_condition

    sc = sufficient_condition(lay.s_star, lay.stable.z_hat, lay.stable.z_hat)
    gamma = np.full(6, 1 + 0.999 * rho)
    gamma[sc.j] = 1 - 0.999 * rho
    margin = sufficient_condition(lay.s_star, lay.stable.z_hat / gamma, lay.stable.z_hat).margin
    assert 0.99 < margin < 1.0


def test_bad_input_is_refused():
    with pytest.raises(ShapeMismatchError):
        robustness_margin(np.zeros((4, 2)) + np.arange(4)[:, None] * 0.1, [1.0, 1.0])


@SETTINGS
@given(layouts())
def test_witness_is_destabilizing_and_lies_in_its_box(lay):
    s, z_hat, _ = lay
    m = robustness_margin(s, z_hat, search_directions=16, refine=10)
    assert 0 < m.paper <= m.lower <= m.upper
    if m.witness_z is not None:
        gamma = z_hat / m.witness_z
        assert np.abs(gamma - 1).max() <= m.upper + 1e-12
        assert _unstable(s, z_hat, m.witness_z)
        assert closed_loop_eigenvalues(s, m.witness_z, z_hat)[0].real >= -1e-9


@SETTINGS
@given(layouts())
def test_nothing_inside_the_certified_box_is_unstable(lay):
    s, z_hat, rng = lay
    n = len(z_hat)
    m = robustness_margin(s, z_hat, search_directions=8, refine=5)
    rho = m.lower * (1 - 1e-9)
    half = vertex_signs(n)
    signs = np.vstack([half, -half])  # every vertex of the box
    inner = rng.uniform(-1.0, 1.0, size=(64, n))  # interior points
    gammas = 1.0 + rho * np.vstack([signs, inner])
    Q = q11_matrix(s, z_hat / gammas, z_hat)
    assert routh_hurwitz_stable(Q).all()
