"""Issue 12, library defects: bad input to the analysis API raises a project exception (an
InvalidInputError subclass) with a specific message, or gets the correct finite answer; never a
numpy exception, never a silent wrong answer. Each case below failed on 5e156b3 (numpy's
IndexError / LinAlgError / TypeError, a warning and a truncated value, or a wrong verdict)."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from controllers import camera, depth, interaction, lie, maps, outcome, stability
from controllers.errors import (
    ConfigurationError,
    DegenerateLayoutError,
    IllConditionedError,
    InvalidInputError,
    NonFiniteError,
    RenderingUnavailableError,
    ShapeMismatchError,
)
from controllers.ibvs import ConstantGain, IBVSLaw

K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
S = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.12], [0.02, 0.03]])
Z = np.array([1.0, 1.1, 0.9, 1.05, 0.95])
P = S * 500 + [320, 240]
TH, PH = np.linspace(0, 6, 7), np.linspace(0, 1.4, 5)
N = np.array([0.0, 0.0, 1.0])


def _raises(kind, fn, match=None):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a warning (complex truncation, overflow) is a failure
        with pytest.raises(kind, match=match):
            fn()


# --- 3: negative seeds ---------------------------------------------------------------------
def test_negative_or_non_integer_seeds_are_project_errors():
    _raises(InvalidInputError, lambda: depth.PerturbedDepth.draw(5, 0.1, -1), "seed")
    _raises(InvalidInputError, lambda: depth.PerturbedDepth.draw(5, 0.1, 1.5), "seed")
    _raises(InvalidInputError, lambda: depth.PerturbedDepth.draw(0, 0.1, 0), "n must")
    from sim.world import WorldConfig

    for bad in (-1, 2.5, True):
        with pytest.raises((InvalidInputError, ConfigurationError), match="seed"):
            WorldConfig(seed=bad)


# --- 5: the planar map refuses what the per-cell reference refuses ---------------------------
@pytest.mark.parametrize(
    "pixels, kind",
    [
        (np.array([[1.0, 1], [2, 2], [3, 3], [4, 4]]) * 10 + 300, DegenerateLayoutError),
        (np.full((4, 2), 300.0), DegenerateLayoutError),
        (P * 1e6, IllConditionedError),
    ],
    ids=["collinear", "coincident", "1e6 px"],
)
def test_planar_map_refuses_degenerate_layouts(pixels, kind):
    _raises(kind, lambda: maps.planar_stability_map(pixels, K, N, 1.0, TH, PH))
    _raises(kind, lambda: maps.planar_stability_map_loop(pixels, K, N, 1.0, TH, PH))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_planar_map_refuses_non_finite_grids(bad):
    _raises(NonFiniteError, lambda: maps.planar_stability_map(P, K, N, 1.0, [bad, 0.1], PH))
    _raises(NonFiniteError, lambda: maps.planar_stability_map(P, K, N, 1.0, TH, [0.1, bad]))


def test_planar_map_of_a_good_layout_matches_the_reference():
    fast = maps.planar_stability_map(P, K, N, 1.0, TH, PH)
    assert np.array_equal(fast, maps.planar_stability_map_loop(P, K, N, 1.0, TH, PH))
    assert {0, 1} <= set(np.unique(fast).tolist())  # the test can tell stable from unstable


# --- 9: intrinsics never reach numpy ---------------------------------------------------------
@pytest.mark.parametrize(
    "K_bad, kind, match",
    [
        (np.diag([1.0, 0.0, 1.0]), InvalidInputError, "focal"),
        (np.diag([0.0, 500.0, 1.0]), InvalidInputError, "focal"),
        (np.array([[-500.0, 0, 320], [0, 500, 240], [0, 0, 1]]), InvalidInputError, "focal"),
        (np.array([[500.0, 0, 320], [0, 500, 240], [1, 0, 1]]), InvalidInputError, "last row"),
        (np.full((3, 3), np.nan), NonFiniteError, "K"),
        (np.eye(2), ShapeMismatchError, "3×3"),
    ],
    ids=["singular", "fx=0", "fx<0", "junk row", "nan", "2x2"],
)
def test_bad_intrinsics_are_named(K_bad, kind, match):
    _raises(kind, lambda: camera.pixels_to_normalized(P, K_bad), match)
    _raises(kind, lambda: stability.equilibrium_from_pixels(P, Z, Z, K_bad), match)
    _raises(kind, lambda: stability.equilibrium_from_pixels(P, Z, Z, K, K_bad), match)
    _raises(kind, lambda: camera.normalized_to_pixels(S, K_bad), match)


def test_nan_in_K_is_not_reported_as_nan_in_s():
    with pytest.raises(NonFiniteError) as err:
        stability.equilibrium_from_pixels(P, Z, Z, np.full((3, 3), np.nan))
    assert "s holds" not in str(err.value) and "K" in str(err.value)


# --- 10: extreme magnitudes: the right answer, or a refusal naming the units ------------------
@pytest.mark.parametrize("unit", [1e-9, 1e-3, 1e3, 1e9])
def test_depth_units_do_not_change_the_verdict(unit):
    ref = stability.predict(S, Z, 0.9 * Z[::-1])
    got = stability.predict(S, unit * Z, unit * 0.9 * Z[::-1])
    np.testing.assert_allclose(got.eigenvalues, ref.eigenvalues, atol=1e-6)
    assert got.stable == ref.stable and got.routh_hurwitz == ref.routh_hurwitz
    np.testing.assert_allclose(got.sufficient.margin, ref.sufficient.margin, rtol=1e-6)


@pytest.mark.parametrize("zt, zh", [(1e-300, 1.0), (1e20, 1.0), (1.0, 1e-320), (1.0, 1e300)])
def test_unresolvable_depth_ratios_are_refused_not_answered(zt, zh):
    _raises(IllConditionedError, lambda: stability.predict(S, zt * Z, zh * Z))
    _raises(IllConditionedError, lambda: stability.closed_loop_eigenvalues(S, zt * Z, zh * Z))


def test_pixels_given_as_normalized_coordinates_are_named():
    _raises(IllConditionedError, lambda: stability.predict(P * 1e3, Z, Z), "pixels")


def test_collinear_points_are_still_called_collinear():
    line = np.c_[np.linspace(-0.1, 0.1, 3), np.linspace(-0.1, 0.1, 3)]
    _raises(
        DegenerateLayoutError, lambda: stability.predict(line, np.ones(3), np.ones(3)), "collinear"
    )
    same = np.full((5, 2), 0.05)
    _raises(DegenerateLayoutError, lambda: stability.predict(same, Z, Z), "coincident")


def test_closed_loop_matrix_keeps_its_units():
    Q1 = stability.closed_loop_matrix(S, Z, 1.2 * Z)
    Q2 = stability.closed_loop_matrix(S, 1e3 * Z, 1.2e3 * Z)
    np.testing.assert_allclose(Q2[:3, :3], Q1[:3, :3], atol=1e-9)
    np.testing.assert_allclose(Q2[:3, 3:], 1e3 * Q1[:3, 3:], atol=1e-6)  # m/rad blocks
    np.testing.assert_allclose(Q2[3:, :3], 1e-3 * Q1[3:, :3], atol=1e-12)


# --- 11: non-project exceptions --------------------------------------------------------------
@pytest.mark.parametrize(
    "fn",
    [
        lambda: stability.sufficient_condition(S, Z, np.ones((2, 5))),
        lambda: stability.sufficient_condition(S, Z, Z, j=2.7),
        lambda: stability.sufficient_condition(S, Z, Z, j=True),
        lambda: stability.sufficient_condition(S, Z, Z, j="1"),
        lambda: stability.sufficient_condition(S, Z, Z, j=5),
        lambda: interaction.pseudo_inverse(np.full((10, 6), np.nan)),
        lambda: interaction.pseudo_inverse(np.zeros((0, 6))),
        lambda: interaction.pseudo_inverse(np.ones(6)),
        lambda: interaction.interaction_matrix(np.zeros((3, 5, 2)) + S, np.ones((2, 5))),
        lambda: camera.pixels_to_normalized(np.ones((3, 2)), np.eye(2)),
        lambda: maps.delta_region_exact(S, Z, 9, np.zeros((2, 4))),
        lambda: maps.delta_region_exact(S, Z, 1.5, np.zeros((2, 4))),
        lambda: maps.delta_region_linear(S, Z, 9, np.zeros((2, 4))),
        lambda: outcome.departure_iteration(np.zeros((2, 0))),
        lambda: depth.ConstantDepth("a"),
        lambda: depth.ScaledDepth(None),
        lambda: depth.PlanarDepth(math.nan, 0.1),
        lambda: camera.Intrinsics("a", 1, 1, 1),
        lambda: camera.Intrinsics.from_fovy(45, "a", 10),
        lambda: lie.se3_exp("abcdef"),
        lambda: lie.skew([1, 2]),
        lambda: lie.so3_log(np.full((3, 3), np.nan)),
        lambda: lie.rotation_angle(np.ones(3)),
        lambda: lie.invert(np.ones(3)),
        lambda: IBVSLaw(S, Z, gain=-5.0),
    ],
)
def test_bad_calls_raise_project_errors(fn):
    _raises(InvalidInputError, fn)


def test_empty_series_are_project_errors():
    from controllers.outcome import OutcomeCriteria

    c = OutcomeCriteria()
    e = np.zeros(0)
    _raises(InvalidInputError, lambda: outcome.classify_series(e, e, e, e, e, e.astype(bool), c))
    assert outcome.departure_iteration(np.zeros(0)) is None  # "never": a correct answer


def test_a_float_gain_is_a_constant_gain_at_once():
    law = IBVSLaw(S, Z, gain=5.0)
    assert law.gain == ConstantGain(5.0)
    assert np.all(np.isfinite(law.compute(S + 0.01).v))


# --- 12: complex inputs are refused, not truncated --------------------------------------------
@pytest.mark.parametrize(
    "fn",
    [
        lambda: interaction.interaction_matrix(S + 1e-3j, Z),
        lambda: stability.closed_loop_eigenvalues(S, Z + 1j, Z),
        lambda: stability.predict(S, Z, Z * (1 + 0j) + 1e-9j),
        lambda: stability.routh_hurwitz_stable(-np.eye(3) + 0.1j),
        lambda: camera.pixels_to_normalized(P + 1j, K),
        lambda: maps.planar_stability_map(P, K + 0j * 1, N + 1j, 1.0, TH, PH),
    ],
)
def test_complex_inputs_are_refused(fn):
    _raises(InvalidInputError, fn, "complex")


# --- 13: Routh–Hurwitz on NaN / inf has no verdict -------------------------------------------
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_routh_hurwitz_refuses_non_finite(bad):
    F = -np.eye(3)
    F[0, 1] = bad
    _raises(NonFiniteError, lambda: stability.routh_hurwitz_stable(F))


@pytest.mark.parametrize("scale", [1e-200, 1e-20, 1.0, 1e20, 1e200])
def test_routh_hurwitz_verdict_does_not_depend_on_the_magnitude(scale):
    stable = np.array([[-1.0, 0.2, 0], [0, -2, 0.1], [0.3, 0, -0.5]])
    unstable = stable + np.diag([0, 0, 1.0])
    assert bool(stability.routh_hurwitz_stable(scale * stable))
    assert not bool(stability.routh_hurwitz_stable(scale * unstable))


# --- 6: a bad MUJOCO_GL is told as such, at render time ---------------------------------------
def test_gl_typo_is_named_as_a_typo():
    from sim.gl import gl_typo

    assert gl_typo("egl") is None and gl_typo(None) is None and gl_typo("disable") is None
    msg = gl_typo("elg")
    assert "typo" in msg and "'egl'" in msg and "install" not in msg.lower()
    assert isinstance(RenderingUnavailableError(msg), RenderingUnavailableError)
