"""Issue 12: a hypothesis fuzz over the public analysis API. Every call gives a finite answer
or raises a project exception (an InvalidInputError subclass); never a numpy exception, a
warning turned silent truncation, a NaN or an inf. Kept small for CI (a few seconds)."""

from __future__ import annotations

import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers import camera, depth, interaction, maps, stability
from controllers.errors import InvalidInputError

SETTINGS = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,  # deterministic in CI
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)

_special = st.sampled_from([0.0, -0.0, 1.0, -1.0, 1e-320, 1e-300, 1e300, np.inf, -np.inf, np.nan])
_number = st.one_of(st.floats(-1e3, 1e3), st.floats(allow_nan=True, allow_infinity=True), _special)
_junk = st.one_of(
    st.none(),
    st.text(max_size=3),
    st.booleans(),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.integers(-3, 3), max_size=4),
)


def _array(shape_st):
    return shape_st.flatmap(
        lambda shape: st.lists(
            _number, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))
        ).map(lambda v: np.array(v, dtype=float).reshape(shape))
    )


_n = st.integers(0, 6)
_points = st.one_of(
    _n.flatmap(lambda n: _array(st.just((n, 2)))),
    _array(st.sampled_from([(2,), (3, 3), (2, 4, 2), (0, 2)])),
    # mostly sane layouts, so the answering branch is exercised too
    st.integers(3, 6).flatmap(
        lambda n: st.lists(
            st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)), min_size=n, max_size=n
        ).map(np.array)
    ),
    _junk,
)
_depths = st.one_of(
    _n.flatmap(lambda n: _array(st.just((n,)))),
    st.integers(3, 6).flatmap(
        lambda n: st.lists(st.floats(0.2, 3.0), min_size=n, max_size=n).map(np.array)
    ),
    _array(st.sampled_from([(2, 4), ()])),
    _junk,
)
_K = st.one_of(
    st.just(np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])),
    _array(st.sampled_from([(3, 3), (2, 2), (3,)])),
    _junk,
)


def _check(fn, *args, **kw):
    """Call fn: a finite answer or an InvalidInputError (a numpy error or warning fails)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            out = fn(*args, **kw)
        except InvalidInputError:
            return None
    values = out if isinstance(out, tuple) else (out,)
    for v in values:
        if isinstance(v, stability.StabilityVerdict):
            v = v.eigenvalues
        if isinstance(v, stability.SufficientCondition):
            v = np.r_[v.mu, v.margin, v.delta_bound]
        if isinstance(v, stability.BatchVerdict):
            v = np.r_[np.ravel(v.max_real), np.ravel(0.0 if v.margin is None else v.margin)]
        a = np.asarray(v)
        if a.dtype.kind in "fc":
            assert np.all(np.isfinite(a)), (fn.__name__, a)
    return out


def _predict_from_pixels(p, z, zh, K, K_hat):
    return stability.predict_at(stability.equilibrium_from_pixels(p, z, zh, K, K_hat))


def _predict_batch_from_pixels(p, z, zh, K, K_hat):
    return stability.predict_batch_at(stability.equilibrium_from_pixels(p, z, zh, K, K_hat))


def _fit(s, z):
    """z of the same length as s when both are arrays (so the answering branch is reached)."""
    if isinstance(s, np.ndarray) and isinstance(z, np.ndarray) and s.ndim == 2 and z.ndim == 1:
        if len(z) and len(s):
            return np.resize(z, len(s))
    return z


@SETTINGS
@given(_points, _depths, _depths)
def test_stability_api_answers_finitely_or_refuses(s, z, zh):
    z, zh = _fit(s, z), _fit(s, zh)
    for fn in (
        stability.closed_loop_eigenvalues,
        stability.q11_matrix,
        stability.predict,
        stability.predict_batch,
        stability.sufficient_condition,
    ):
        _check(fn, s, z, zh)
    _check(stability.sufficient_mu, s, zh)
    _check(interaction.interaction_matrix, s, z)
    _check(maps.sufficient_blocks, s, zh)


@SETTINGS
@given(_points, _depths, _depths, _K, _K)
def test_intrinsics_paths_answer_finitely_or_refuse(s, z, zh, K, K_hat):
    z, zh = _fit(s, z), _fit(s, zh)
    with np.errstate(over="ignore", invalid="ignore"):
        p = s * 500 + 300 if isinstance(s, np.ndarray) else s
    _check(_predict_from_pixels, p, z, zh, K, K_hat)
    _check(_predict_batch_from_pixels, p, z, zh, K, K_hat)
    _check(camera.pixels_to_normalized, p, K)
    _check(camera.normalized_to_pixels, s, K)


@SETTINGS
@given(st.one_of(_array(st.sampled_from([(3, 3), (2, 3, 3), (6, 6), (4,)])), _junk))
def test_matrix_api_answers_finitely_or_refuses(M):
    _check(stability.routh_hurwitz_stable, M)
    _check(interaction.pseudo_inverse, M)


@SETTINGS
@given(
    _points,
    _depths,
    st.one_of(st.integers(-2, 7), _junk),
    st.one_of(_array(st.sampled_from([(3, 4), (4,), (2, 5)])), _junk),
)
def test_delta_regions_answer_or_refuse(s, zh, j, deltas):
    zh = _fit(s, zh)
    _check(maps.delta_region_exact, s, zh, j, deltas)
    _check(maps.delta_region_linear, s, zh, j, deltas)


@SETTINGS
@given(
    _points,
    _K,
    st.one_of(st.just(np.array([0.0, 0.0, 1.0])), _array(st.just((3,))), _junk),
    st.one_of(st.floats(0.1, 3), _number, _junk),
    st.one_of(st.just(np.linspace(0, 6, 4)), _array(st.sampled_from([(3,), (0,), (2, 2)])), _junk),
)
def test_planar_map_answers_or_refuses(s, K, n, d, grid):
    with np.errstate(over="ignore", invalid="ignore"):
        p = s * 500 + 300 if isinstance(s, np.ndarray) else s
    out = _check(maps.planar_stability_map, p, K, n, d, grid, np.linspace(0, 1.4, 3))
    if out is not None:
        assert set(np.unique(out).tolist()) <= {maps.STABLE, maps.UNSTABLE, maps.DISCARDED}


@SETTINGS
@given(st.one_of(_number, _junk), st.one_of(_number, _junk), _points, _depths)
def test_depth_models_answer_or_refuse(a, b, s, z):
    z = _fit(s, z)
    for make in (
        lambda: depth.ConstantDepth(a),
        lambda: depth.ScaledDepth(a),
        lambda: depth.PlanarDepth(a, b),
        lambda: depth.PerturbedDepth.draw(3, a, 0),
        lambda: depth.ExplicitDepth((a, b, 1.0)),
    ):
        model = _check(make)
        if model is not None:
            _check(model.assumed_depths, s, z)
