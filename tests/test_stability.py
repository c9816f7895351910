"""Stability analysis (section III): Q, Q11, Routh–Hurwitz, the sufficient condition."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from controllers import stability
from controllers.camera import Intrinsics, normalized_to_pixels
from controllers.errors import (
    DegenerateLayoutError,
    InvalidInputError,
    NonPositiveDepthError,
    ShapeMismatchError,
    TooFewPointsError,
)
from controllers.interaction import interaction_matrix
from controllers.stability import (
    closed_loop_eigenvalues,
    closed_loop_eigenvalues_at,
    closed_loop_matrix,
    closed_loop_matrix_at,
    equilibrium,
    equilibrium_from_pixels,
    predict,
    predict_at,
    predict_batch,
    predict_batch_at,
    q11_matrix,
    routh_hurwitz_stable,
    sufficient_condition,
)

PAPER_Z_STABLE = np.array([0.91, 0.83, 0.87, 0.86, 0.91, 0.89])


@st.composite
def problems(draw):
    """A random layout s* (n×2), true depths z and an assumed distribution ẑ."""
    n = draw(st.integers(3, 8))
    seed = draw(st.integers(0, 2**32 - 1))
    spread = draw(st.floats(0.05, 0.5))
    err = draw(st.floats(0.0, 0.6))
    rng = np.random.default_rng(seed)
    s = rng.uniform(-spread, spread, (n, 2))
    z = rng.uniform(0.4, 2.0, n)
    z_hat = z * (1.0 + rng.uniform(-err, err, n))
    sv = np.linalg.svd(interaction_matrix(s, z_hat), compute_uv=False)
    assume(sv[-1] / sv[0] > 1e-4)
    return s, z, z_hat


@settings(max_examples=300, deadline=None)
@given(problems())
def test_routh_hurwitz_equals_eigenvalue_sign(problem):
    s, z, z_hat = problem
    Q11 = q11_matrix(s, z, z_hat)
    max_real = np.linalg.eigvals(Q11).real.max()
    assume(abs(max_real) > 1e-9)
    assert bool(routh_hurwitz_stable(Q11)) == (max_real < 0)
    eig = closed_loop_eigenvalues(s, z, z_hat)
    assert (eig.real.max() < 0) == (max_real < 0)


@settings(max_examples=300, deadline=None)
@given(problems())
def test_sufficient_condition_never_holds_when_unstable(problem):
    s, z, z_hat = problem
    sc = sufficient_condition(s, z, z_hat)
    eig = closed_loop_eigenvalues(s, z, z_hat)
    if sc.holds:
        assert eig.real.max() < 0
        # and the Bauer–Fike bound itself: every eigenvalue of F within Σμ|δ| of −1
        F = q11_matrix(s, z, z_hat) / sc.gamma[sc.j]
        assert np.all(np.abs(np.linalg.eigvals(F) + 1.0) <= sc.margin + 1e-9)


@settings(max_examples=200, deadline=None)
@given(problems(), st.floats(0.01, 100.0))
def test_positive_depth_scale_never_changes_verdict(problem, c):
    s, z, z_hat = problem
    a = closed_loop_eigenvalues(s, z, z_hat).real.max()
    b = closed_loop_eigenvalues(s, z, c * z_hat).real.max()
    assume(abs(a) > 1e-9)
    assert (a < 0) == (b < 0)
    # Â^\ → cÂ^\, Γ → cΓ, Â → Â/c: the eigenvalues of Q11 scale exactly by c
    e1 = np.sort_complex(np.linalg.eigvals(q11_matrix(s, z, z_hat)))
    e2 = np.sort_complex(np.linalg.eigvals(q11_matrix(s, z, c * z_hat)))
    np.testing.assert_allclose(np.sort_complex(e1 * c), e2, atol=1e-8 * c * (1 + np.abs(e1).max()))


@settings(max_examples=100, deadline=None)
@given(problems())
def test_exact_depths_give_minus_identity(problem):
    s, z, _ = problem
    np.testing.assert_allclose(closed_loop_matrix(s, z, z), -np.eye(6), atol=1e-8)
    assert sufficient_condition(s, z, z).margin == pytest.approx(0.0, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(problems())
def test_block_triangular_reduction(problem):
    """eig(Q) = eig(Q11) ∪ {−1, −1, −1}, Q12 = 0, Q22 = −I (known intrinsics)."""
    s, z, z_hat = problem
    Q = closed_loop_matrix(s, z, z_hat)
    scale = 1 + np.abs(Q).max()
    np.testing.assert_allclose(Q[:3, 3:], 0.0, atol=1e-8 * scale)
    np.testing.assert_allclose(Q[3:, 3:], -np.eye(3), atol=1e-8 * scale)
    np.testing.assert_allclose(Q[:3, :3], q11_matrix(s, z, z_hat), atol=1e-8 * scale)
    expected = np.concatenate([np.linalg.eigvals(q11_matrix(s, z, z_hat)), [-1, -1, -1]])
    got = closed_loop_eigenvalues(s, z, z_hat)
    np.testing.assert_allclose(np.sort_complex(got), np.sort_complex(expected), atol=1e-6 * scale)


def test_paper_worked_example_deltas():
    """Sec. IV-C: z* = (0.91, 0.83, 0.87, 0.86, 0.91, 0.89), ẑ = 0.88, j = 3 (1-based):
    the paper reports |δ| = 0.047, 0.052, 0.017, 0.039, 0.021 (points 1, 2, 4, 5, 6)."""
    paper = np.array([0.047, 0.052, 0.0, 0.017, 0.039, 0.021])
    s = np.array([[-0.1, -0.1], [0.1, -0.1], [0.0, 0.0], [0.1, 0.1], [-0.1, 0.1], [0.05, -0.02]])
    sc = sufficient_condition(s, PAPER_Z_STABLE, np.full(6, 0.88), j=2)
    # δ_i = Z_j/Z_i − 1 for a uniform estimate: independent of the layout
    np.testing.assert_allclose(sc.delta, PAPER_Z_STABLE[2] / PAPER_Z_STABLE - 1.0, atol=1e-12)
    # two-decimal depths (±0.005) move each δ by at most ≈0.012
    np.testing.assert_allclose(np.abs(sc.delta), paper, atol=0.012)
    # and depths exist within the rounding that reproduce the paper's δ to its 3 decimals
    signs = np.sign(sc.delta)
    z_j = 0.871
    z_rec = z_j / (1.0 + signs * paper)
    np.testing.assert_allclose(z_rec, PAPER_Z_STABLE, atol=0.005)
    sc_rec = sufficient_condition(s, z_rec, np.full(6, 0.88), j=2)
    np.testing.assert_allclose(np.abs(sc_rec.delta), paper, atol=5e-4)


def test_sufficient_condition_fields():
    rng = np.random.default_rng(3)
    s = rng.uniform(-0.3, 0.3, (5, 2))
    z = rng.uniform(0.8, 1.0, 5)
    sc = sufficient_condition(s, z, np.full(5, 0.9))
    others = np.arange(5) != sc.j
    assert sc.j == int(np.argmax(sc.mu))
    assert sc.psi[sc.j] == 1.0 and sc.delta[sc.j] == 0.0
    assert sc.margin == pytest.approx(np.sum(sc.mu[others] * np.abs(sc.delta[others])))
    assert sc.delta_bound == pytest.approx(1 / sc.mu[others].sum())
    assert sc.volume_measure == pytest.approx(np.prod(sc.mu[others]))
    assert sc.region_volume == pytest.approx(2**4 / (24 * np.prod(sc.mu[others])))
    # a uniform error below the bound satisfies the condition
    d = 0.99 * sc.delta_bound
    z_hat = z * (1 + np.where(others, d, 0.0) * np.array([1, -1, 1, -1, 1]))
    # γ_j is 1 here, so δ_i = ±d exactly
    assert sufficient_condition(s, z, z_hat, j=sc.j).holds
    # the sum of Â_i^\ Â_i is I, so Σ μ_i ≥ 1
    assert sc.mu.sum() >= 1.0 - 1e-12


def test_intrinsics_known_equals_normalized_and_wrong_K_changes_Q():
    rng = np.random.default_rng(4)
    s = rng.uniform(-0.3, 0.3, (6, 2))
    z = rng.uniform(0.8, 1.0, 6)
    z_hat = np.full(6, 0.9)
    K = Intrinsics.from_fovy(50.0, 640, 480).K
    p = normalized_to_pixels(s, K)
    known = equilibrium_from_pixels(p, z, z_hat, K, K)
    assert known.intrinsics_known
    np.testing.assert_allclose(
        closed_loop_matrix_at(known), closed_loop_matrix(s, z, z_hat), atol=1e-10
    )
    K_hat = np.diag([1.1, 1.1, 1.0]) @ K
    wrong = equilibrium_from_pixels(p, z, z_hat, K, K_hat)
    Q_wrong = closed_loop_matrix_at(wrong)
    assert np.abs(Q_wrong[:3, 3:]).max() > 1e-3  # no longer block triangular
    # exact depths but wrong K: Q ≠ −I
    Q_exact = closed_loop_matrix_at(equilibrium_from_pixels(p, z, z, K, K_hat))
    assert np.abs(Q_exact + np.eye(6)).max() > 1e-3
    v = predict_at(wrong)
    assert v.sufficient is None and v.routh_hurwitz is None and not v.intrinsics_known
    np.testing.assert_array_equal(v.eigenvalues, closed_loop_eigenvalues_at(wrong))


def test_verdict_combines_everything():
    s = np.array([[-0.2, -0.15], [0.2, -0.15], [0.0, 0.2], [0.05, 0.0]])
    z = np.array([1.0, 1.1, 0.9, 1.05])
    v = predict(s, z, np.full(4, 1.0))
    assert v.stable == (v.max_real < 0)
    assert v.routh_hurwitz == v.stable
    d = v.to_dict()
    assert d["stable"] == v.stable and len(d["eigenvalues_real"]) == 6
    assert "predicted:" in v.summary()


def test_bad_input():
    s = np.array([[-0.2, -0.15], [0.2, -0.15], [0.0, 0.2]])
    with pytest.raises(NonPositiveDepthError):
        closed_loop_eigenvalues(s, [1, 1, 1], [1, 0, 1])
    with pytest.raises(NonPositiveDepthError):
        sufficient_condition(s, [1, -1, 1], [1, 1, 1])
    with pytest.raises(TooFewPointsError):
        predict(s[:2], [1, 1], [1, 1])
    with pytest.raises(ShapeMismatchError):
        predict(s, [1, 1, 1, 1], [1, 1, 1])
    with pytest.raises(DegenerateLayoutError):
        predict(np.array([[0.0, 0.0], [0.1, 0.1], [0.2, 0.2]]), [1, 1, 1], [1, 1, 1])
    with pytest.raises(ShapeMismatchError):
        equilibrium_from_pixels(s * 500 + 300, [1, 1, 1], [1, 1, 1], np.eye(3), np.eye(2))
    with pytest.raises(ShapeMismatchError):
        predict_at(equilibrium(np.stack([s, s]), [1, 1, 1], [1, 1, 1]))
    with pytest.raises(InvalidInputError):
        sufficient_condition(s, [1, 1, 1], [1, 1, 1], j=5)


@pytest.mark.parametrize("known", [True, False])
def test_predict_batch_equals_predict_run_by_run(known):
    rng = np.random.default_rng(11)
    verdicts = set()
    for n in (4, 6, 8):  # one batch of 40 random layouts and depth errors per size
        K = Intrinsics.from_fovy(rng.uniform(40.0, 70.0), 640, 480)
        K_hat = K if known else K.scaled(fx=1.05, fy=0.97)
        p = normalized_to_pixels(rng.uniform(-0.3, 0.3, (40, n, 2)), K.K)
        z = rng.uniform(0.5, 2.0, (40, n))
        zh = z * np.exp(rng.uniform(-0.8, 0.8, (40, n)))
        batch = predict_batch_at(equilibrium_from_pixels(p, z, zh, K.K, K_hat.K))
        assert batch.max_real.shape == (40,)
        for b in range(40):
            v = predict_at(equilibrium_from_pixels(p[b], z[b], zh[b], K.K, K_hat.K))
            assert batch.max_real[b] == pytest.approx(v.max_real, abs=1e-9)
            assert bool(batch.stable[b]) == v.stable
            verdicts.add(v.stable)
            if not known:
                assert batch.routh_hurwitz is None and batch.margin is None
                continue
            assert bool(batch.routh_hurwitz[b]) == v.routh_hurwitz
            assert batch.margin[b] == pytest.approx(v.sufficient.margin, rel=1e-12, abs=1e-15)
    assert verdicts == {True, False}  # both verdicts are exercised


def test_predict_batch_of_normalized_points_equals_predict():
    rng = np.random.default_rng(5)
    s = rng.uniform(-0.3, 0.3, (30, 6, 2))
    z = rng.uniform(0.5, 2.0, (30, 6))
    zh = z * (1.0 + rng.uniform(-0.6, 0.6, (30, 6)))
    batch = predict_batch(s, z, zh)
    for b in range(30):
        v = predict(s[b], z[b], zh[b])
        assert batch.max_real[b] == pytest.approx(v.max_real, abs=1e-9)
        assert bool(batch.stable[b]) == v.stable and bool(batch.routh_hurwitz[b]) == v.routh_hurwitz
        assert batch.margin[b] == pytest.approx(v.sufficient.margin, rel=1e-12, abs=1e-15)
    with pytest.raises(NonPositiveDepthError):  # the batched function validates too
        predict_batch(s, z, -zh)


def test_predict_validates_its_inputs_once(monkeypatch):
    calls = []
    real = stability.as_depths

    def counting(z, n, name="z"):
        calls.append(name)
        return real(z, n, name)

    monkeypatch.setattr(stability, "as_depths", counting)
    s = np.array([[-0.2, -0.15], [0.2, -0.15], [0.0, 0.2], [0.05, 0.0]])
    predict(s, [1.0, 1.1, 0.9, 1.05], np.ones(4))
    assert calls == ["z", "z_hat"]
    calls.clear()
    K = Intrinsics.from_fovy(50.0, 640, 480).K
    predict_at(equilibrium_from_pixels(normalized_to_pixels(s, K), [1.0, 1.1, 0.9, 1.05],
                                       np.ones(4), K))  # fmt: skip
    assert calls == ["z", "z_hat"]
