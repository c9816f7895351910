"""Issue 12: a hypothesis fuzz over the public API of ``controllers/`` (analysis, kinematics,
margin, estimation, gains and limits) and the ``Scenario`` constructor. Every call gives a
finite answer or raises a project exception (the analysis: an InvalidInputError subclass; the
rest: any IBVSError); never a numpy, Pinocchio or Boost.Python exception, a warning turned
silent truncation, a NaN or an inf. Kept small for CI (well under 30 s)."""

from __future__ import annotations

import math
import warnings

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controllers import camera, depth, interaction, maps, stability
from controllers.errors import IBVSError, InvalidInputError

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


# --- kinematics, margin, estimation, gains and limits, Scenario: a project error or an answer --
_SMALL = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
)
_scalar = st.one_of(_number, _junk, st.integers(-3, 5))
_count = st.one_of(st.integers(-2, 4), st.floats(-2, 4), _junk, st.just(np.nan))


def _answer(fn, *args, **kw):
    """Call fn: its answer, or None for a project error (IBVSError). Any other exception, or a
    warning (a complex value truncated, an overflow), fails the property."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            return fn(*args, **kw)
        except IBVSError:
            return None


def _finite(*arrays):
    for a in arrays:
        assert np.all(np.isfinite(np.asarray(a, dtype=float))), a


_KIN = None


def _kin():
    global _KIN
    if _KIN is None:
        from controllers.kinematics import PandaKinematics
        from sim.robot_description import (
            ARM_JOINT_NAMES,
            FINGER_JOINT_NAMES,
            HAND_LINK,
            panda_urdf_path,
            share_dir,
        )

        _KIN = PandaKinematics.from_urdf(
            panda_urdf_path(), share_dir(), np.eye(4), ARM_JOINT_NAMES, HAND_LINK,
            {n: 0.02 for n in FINGER_JOINT_NAMES},
        )  # fmt: skip
    return _KIN


_q = st.one_of(
    st.lists(st.floats(-2.5, 2.5), min_size=7, max_size=7).map(np.array),
    _array(st.sampled_from([(7,), (6,), (2, 7)])),
    _junk,
)
_twist = st.one_of(
    st.lists(st.floats(-2, 2), min_size=6, max_size=6).map(np.array),
    _array(st.sampled_from([(6,), (3,)])),
    st.sampled_from([1e150, 1e300, 1e308, 1.7e308]).map(
        lambda m: m * np.r_[1.0, -0.5, 0, 0, 0.2, 0]
    ),
    _junk,
)


@_SMALL
@given(_q, _twist, st.one_of(st.none(), _scalar), st.one_of(st.none(), _scalar), _scalar)
def test_kinematics_answers_or_refuses(q, twist, dt, damping, tol):
    from controllers.kinematics import DLSConfig, twist_to_joint_velocities

    kin = _kin()
    for fn in (kin.camera_pose, kin.camera_jacobian, kin.hand_pose):
        out = _answer(fn, q)
        if out is not None:
            _finite(out)
    _answer(kin.within_limits, q, tol)
    _answer(kin.link_poses, q, [tol] if not isinstance(tol, str) else tol)
    cfg = None if damping is None else _answer(DLSConfig, damping=damping)
    res = _answer(twist_to_joint_velocities, kin, q, twist, cfg, dt)
    if res is not None:
        _finite(res.qdot, res.achieved_twist, res.twist_error)
        assert np.all(np.abs(res.qdot) <= kin.v_max * (1 + 1e-9) + 1e-12)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(_q, _scalar, _count, _count, _count)
def test_inverse_kinematics_answers_or_refuses(q, tol, max_iterations, restarts, seed):
    from controllers.kinematics import inverse_kinematics

    kin = _kin()
    T = kin.camera_pose(kin.q_mid())
    out = _answer(
        inverse_kinematics, kin, T, q, tol_translation=tol, tol_rotation=1e-6,
        max_iterations=max_iterations, restarts=restarts, seed=seed,
    )  # fmt: skip
    if out is not None:
        assert kin.within_limits(out)


_layout = st.integers(3, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)), min_size=n, max_size=n),
        st.lists(st.floats(0.3, 2.0), min_size=n, max_size=n),
    ).map(lambda p: (np.array(p[0]), np.array(p[1])))
)


@_SMALL
@given(st.one_of(_layout, st.tuples(_points, _depths)), _count, _count, _count)
def test_margin_answers_or_refuses(layout, directions, refine, seed):
    from controllers.margin import certified_margin, robustness_margin

    s, zh = layout
    zh = _fit(s, zh)
    m = _answer(robustness_margin, s, zh, search_directions=directions, refine=refine, seed=seed)
    if m is not None:
        assert 0 <= m.paper <= m.lower <= 1 and m.lower <= m.upper
    out = _answer(certified_margin, s, zh, seed=seed)
    if out is not None:
        _finite(out)


@_SMALL
@given(_layout, st.one_of(_array(st.sampled_from([(3,), (6,), (4,)])), _junk), _scalar, _count)
def test_estimation_answers_or_refuses(layout, bounds, alpha, n):
    from controllers import estimation

    s, zh = layout
    for fn, args in (
        (estimation.chi2_upper_factor, (n, alpha)),
        (estimation.bound_factor, (n, alpha)),
        (estimation.ratio_bound, (bounds, n, alpha)),
    ):
        out = _answer(fn, *args)
        if out is not None:
            assert not np.any(np.isnan(out))
    cert = _answer(estimation.certify, s, zh, bounds)
    if cert is not None:
        assert not cert.holds or np.all(cert.bounds >= 0)
    _answer(estimation.ExplorationPlan, max_motion_m=alpha, check_every=n, min_views=n)
    _answer(estimation.InverseDepthFilter, alpha, certify_every=n)
    X = zh[:, None] * np.c_[s, np.ones(len(s))]
    T_init = np.eye(4) if isinstance(bounds, str) else _answer(np.asarray, bounds)
    _answer(estimation.pnp, s, X, np.eye(4), iterations=n)
    _answer(estimation.pnp, s, X, T_init)
    _answer(estimation.Exploration, np.stack([np.eye(4)] * 3), np.stack([s] * 3), s, alpha)


@_SMALL
@given(_scalar, _scalar, _scalar, _twist, st.one_of(_points, st.just(None)))
def test_gains_limits_and_the_law_answer_or_refuse(a, b, c, twist, s):
    from controllers.ibvs import AdaptiveGain, ConstantGain, IBVSLaw, TwistLimit, as_gain

    for make in (
        lambda: ConstantGain(a),
        lambda: AdaptiveGain(a, b, c),
        lambda: as_gain(a),
    ):
        gain = _answer(make)
        if gain is not None:
            assert math.isfinite(gain(1.0)) and gain(1.0) > 0
    lim = _answer(TwistLimit, a, b)
    if lim is not None:
        out = _answer(lim.apply, twist)
        if out is not None:
            v, k = out
            _finite(v, k)
            assert 0 <= k <= 1
    S = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.12]])
    law = _answer(IBVSLaw, S, np.ones(4), gain=a, limit=lim if lim is not None else TwistLimit())
    if law is not None:
        cmd = _answer(law.compute, S + 0.01 if s is None else s)
        if cmd is not None:
            _finite(cmd.v, cmd.e)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(
    st.one_of(st.just(0.02), _scalar),
    st.one_of(st.just((0.0, 0.0, 1e-3)), st.lists(_scalar, max_size=4), _junk),
    st.one_of(st.just((1.0, 1.0, 1.0, 1.0)), st.lists(_number, min_size=4, max_size=4), _junk),
    st.one_of(st.just(600), _count),
    st.sampled_from(["criteria", "camera", "dls", "gain", "noise_px", "estimation", None]),
    _scalar,
)
def test_scenario_answers_or_refuses(period, translation, factors, steps, field, junk):
    from controllers.depth import ExactDepth
    from scenarios.core.scenario import Scenario

    S = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.12]])
    X = np.c_[S, np.ones(4)]
    kw = dict(
        world="free_camera", control_period=period, initial_translation=translation,
        intrinsics_factors=factors, steps=steps,
    )  # fmt: skip
    if field is not None:
        kw[field] = junk
    scn = _answer(Scenario.from_points, "fuzz", X, ExactDepth(), **kw)
    if scn is not None:
        assert scn.control_period > 0 and scn.steps >= 1
        assert all(math.isfinite(v) for v in scn.initial_translation)
