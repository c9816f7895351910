"""The compiled batch (controllers.kernels) against its oracle, the numpy batch
(controllers.batch.servo_batch), and its single-run entry against the generic servo loop.

Random layouts of 3–16 points, every law, ẑ* fixed or ẑ = γ⊙Z(t), K̂ ≠ K, with and without
pixel noise (the same seeds): the series, the final errors, the outcomes, their iterations,
the reached iterations, the horizons and the observed rates must agree. The kernels compile
once per test session (and are cached on disk across sessions).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from controllers.batch import servo_batch
from controllers.camera import Intrinsics
from controllers.errors import DegenerateLayoutError
from controllers.lie import offset_pose
from controllers.outcome import (
    RATE_GROWTH,
    MonitorSample,
    MonitorState,
    OutcomeCriteria,
    observed_rate,
    update,
)

kernels = pytest.importorskip("controllers.kernels")

LAWS = ("desired", "current", "mean")
K = Intrinsics(fx=554.3, fy=554.3, cx=319.5, cy=239.5)
K_HAT = K.scaled(fx=1.04, fy=0.97, cx=1.01, cy=0.99)
W, H = 640, 480
#: relative tolerance (absolute below 1) of the series and final values: round-off (1e-16)
#: grown by the unstable runs over the horizon (measured ≤ 2e-12 here)
RTOL = 1e-11
#: tolerances that no run reaches: every run lasts the cap (the physics alone is compared)
NEVER = OutcomeCriteria(
    feature_tol_px=1e-300,
    translation_tol=1e-300,
    rotation_tol=1e-300,
    twist_dead=1e-300,
    max_translation=10.0,
    divergence_floor_px=1e9,
    max_iterations=80,
)


def layouts(B: int, n: int, seed: int, spread: float = 0.25):
    """B random layouts of n points in front of the desired camera, per-point ẑ* errors up to
    ``spread`` and start poses a few mm / degrees away."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.5, 1.2, (B, n))
    X = np.stack([rng.uniform(-0.3, 0.3, (B, n)) * z, rng.uniform(-0.25, 0.25, (B, n)) * z, z], -1)
    zh = z * (1.0 + rng.uniform(-spread, spread, (B, n)))
    T0 = np.stack(
        [
            offset_pose(np.eye(4), rng.normal(0, 0.01, 3), rng.normal(0, math.radians(2), 3))
            for _ in range(B)
        ]
    )
    return X, zh, T0


def settings(criteria, choice, **kw):
    return dict(
        intrinsics=K, width=W, height=H, lam=5.0, dt=0.04, criteria=criteria, choice=choice, **kw
    )


def close(a, b, rtol):
    """Equal to rtol relative (absolute below 1), NaN where the other is NaN."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    same_nan = np.array_equal(np.isnan(a), np.isnan(b))
    ok = np.abs(np.nan_to_num(a - b)) <= rtol * np.maximum(1.0, np.abs(np.nan_to_num(a)))
    return same_nan and bool(ok.all())


SERIES = ("feature_error_px", "translation_norm", "twist_norm")


@pytest.mark.parametrize("choice", LAWS)
@pytest.mark.parametrize("ratio", [False, True])
def test_the_physics_is_the_numpy_batch(choice, ratio):
    """Every run to the cap: the series of ‖p − p*‖, ‖t‖, ‖v‖ (and ‖θu‖, the arccos of the
    trace: ill-conditioned near 0, so to 1e-7 rad) equal the oracle's, K̂ ≠ K, for the runs
    that stay within 200 px of the goal (a flying-off run amplifies round-off; the monitor has
    decided it long before: see the verdict tests)."""
    for n, seed in ((4, 1), (6, 2), (16, 3)):
        X, zh, T0 = layouts(24, n, seed, spread=0.1)
        gamma = np.random.default_rng(seed).uniform(0.9, 1.1, zh.shape) if ratio else None
        kw = settings(NEVER, choice, intrinsics_hat=K_HAT, depth_ratio=gamma, keep_series=True)
        a = servo_batch(X, zh, T0, **kw)
        b = kernels.servo_batch_kernel(X, zh, T0, **kw)
        assert np.array_equal(a.iterations, b.iterations)
        near = ~(np.nanmax(a.feature_error_px, axis=1) > 200)
        assert near.mean() > 0.75
        for name in SERIES:
            assert close(getattr(a, name)[near], getattr(b, name)[near], RTOL), (n, name)
        assert np.nanmax(np.abs(a.rotation_norm - b.rotation_norm)[near]) < 1e-7
        for name in ("final_feature_error_px", "final_translation_norm", "max_retreat"):
            assert close(getattr(a, name)[near], getattr(b, name)[near], RTOL), name


def test_a_changed_gain_is_seen():
    """The comparison can fail: λ changed by 1e-9 relative moves the series beyond it."""
    X, zh, T0 = layouts(8, 6, 4, spread=0.1)
    a = servo_batch(X, zh, T0, **settings(NEVER, "current", keep_series=True))
    kw = settings(NEVER, "current", keep_series=True)
    kw["lam"] *= 1 + 1e-9
    b = kernels.servo_batch_kernel(X, zh, T0, **kw)
    assert not close(a.translation_norm, b.translation_norm, RTOL)


INTEGERS = (
    "outcome_iteration",
    "iterations",
    "reached_iteration",
    "horizon",
    "decide_steps",
    "rate_window_start",
    "rate_window_end",
)
RATES = ("observed_rate", "predicted_rate", "predicted_rate_sampled")
#: the observed rate's window reaches down to RESOLUTION_PX (1e-9 px), where ‖p − p*‖ itself
#: carries the round-off of p − p* (~1e-13 px for p ~ 300 px, 1e-4 of the value): two exact
#: implementations agree there to a few 1e-6 (measured ≤ 4e-6), not to machine precision
RATE_RTOL = 1e-5
FINALS = ("final_feature_error_px", "final_translation_norm", "min_feature_error_px", "max_retreat")


def assert_same_verdicts(a, b):
    """Identical outcomes and iterations, predicted rates to 1e-9 relative (observed rates to
    RATE_RTOL), final values to RTOL for
    the runs that stayed within 200 px of the goal (beyond, a flying-off run's round-off is
    amplified: only its outcome and iterations are compared)."""
    assert a.outcomes == b.outcomes
    for name in INTEGERS:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for name, rtol in zip(RATES, (RATE_RTOL, 1e-9, 1e-9)):
        x, y = getattr(a, name), getattr(b, name)
        assert np.array_equal(np.isnan(x), np.isnan(y)), name
        assert np.allclose(np.nan_to_num(x), np.nan_to_num(y), rtol=rtol, atol=1e-9), name
    near = ~(a.final_feature_error_px > 200)
    for name in FINALS:
        assert close(getattr(a, name)[near], getattr(b, name)[near], RTOL), name
    assert near.mean() > 0.8


CRITERIA = OutcomeCriteria(max_iterations=150)


@pytest.mark.parametrize("choice", LAWS)
def test_the_verdicts_are_the_numpy_batch(choice):
    """The whole batch with the house's criteria: random layouts of 3, 6 and 16 points, ẑ*
    off by up to 30 % per point, fixed ẑ* or ẑ = γ⊙Z(t), K̂ ≠ K: a mix of outcomes."""
    seen = set()
    for n, seed in ((3, 11), (6, 12), (16, 13)):
        X, zh, T0 = layouts(48, n, seed, spread=0.3)
        for gamma in (None, np.random.default_rng(seed).uniform(0.8, 1.2, zh.shape)):
            kw = settings(CRITERIA, choice, intrinsics_hat=K_HAT, depth_ratio=gamma)
            a = servo_batch(X, zh, T0, **kw)
            b = kernels.servo_batch_kernel(X, zh, T0, **kw)
            assert_same_verdicts(a, b)
            seen.update(a.outcomes)
    assert len(seen) >= 3, seen


@pytest.mark.parametrize("choice", LAWS)
def test_noise_from_the_same_seeds_gives_the_same_runs(choice):
    X, zh, T0 = layouts(32, 6, 21, spread=0.2)
    seeds = np.arange(100, 132)
    for every in (50, 7):
        kw = settings(CRITERIA, choice, noise_px=0.5, seeds=seeds, check_every=every)
        a = servo_batch(X, zh, T0, keep_series=True, **kw)
        b = kernels.servo_batch_kernel(X, zh, T0, keep_series=True, **kw)
        assert_same_verdicts(a, b)
        assert close(a.feature_error_px, b.feature_error_px, RTOL)
    other = kernels.servo_batch_kernel(X, zh, T0, keep_series=True, **{**kw, "seeds": seeds + 1})
    assert not close(a.feature_error_px, other.feature_error_px, RTOL)


def test_hold_to_end_and_given_horizons():
    X, zh, T0 = layouts(32, 5, 31, spread=0.3)
    gamma = np.random.default_rng(3).uniform(0.8, 1.2, zh.shape)
    for kw in ({"hold_to_end": True}, {"decide_steps": np.arange(32) % 7 - 1}):
        kw = settings(CRITERIA, "current", depth_ratio=gamma, **kw)
        assert_same_verdicts(
            servo_batch(X, zh, T0, **kw), kernels.servo_batch_kernel(X, zh, T0, **kw)
        )


def _fold(samples, criteria, n_decide, hold):
    state = MonitorState()
    for s in samples:
        state = update(state, s, criteria, n_decide, hold)
        if state.outcome is not None:
            break
    return state


def test_the_monitor_is_the_fold_of_update():
    """The kernel's monitor step, folded, gives outcome.update's outcome, iteration, reached
    iteration and horizon, on random sample sequences that hit every rule."""
    kernels._jit()
    crit = OutcomeCriteria(dwell=3, max_iterations=40, decide_factor=20.0)
    rng = np.random.default_rng(5)
    seen = set()
    for trial in range(600):
        T = int(rng.integers(5, 40))
        fe = np.exp(rng.normal(-1.5, 2.0)) * np.exp(np.cumsum(rng.normal(-0.2, 0.6, T)))
        te = np.where(rng.random(T) < 0.8, 1e-5, 1e-3)
        te[rng.random(T) < 0.01] = 2.0
        re = np.where(rng.random(T) < 0.9, 1e-5, 1e-2)
        tw = np.where(rng.random(T) < 0.3, 1e-7, 1e-2)
        md = np.where(rng.random(T) < 0.01, 0.01, 0.5)
        vis = rng.random(T) > 0.01
        fe[rng.random(T) < 0.005] = np.nan
        n_decide = int(rng.choice([-1, 1, 5, 12]))
        hold = bool(rng.random() < 0.2)
        samples = [
            MonitorSample(
                k,
                float(fe[k]),
                float(te[k]),
                float(re[k]),
                float(tw[k]),
                float(md[k]),
                bool(vis[k]),
            )
            for k in range(T)
        ]
        want = _fold(samples, crit, n_decide, hold)
        cf, ci = kernels._criteria_vectors(crit, hold)
        mn, conv, stall, reached, code, k = math.inf, 0, 0, -1, -1, -1
        for k in range(T):
            f = fe[k]
            mn = f if f < mn else mn
            back = fe[k - crit.dwell + 1] if k >= crit.dwell - 1 else math.nan
            code, conv, stall, reached, horizon = kernels._monitor(
                k, f, te[k], re[k], tw[k], md[k], vis[k], mn, conv, stall, reached, n_decide,
                cf, ci, back,
            )  # fmt: skip
            if code >= 0:
                break
        name = None if code < 0 else list(kernels.Outcome)[code]
        assert name == want.outcome, (trial, name, want.outcome)
        if code >= 0:
            assert k == want.outcome_iteration
        assert (None if reached < 0 else reached) == want.reached_iteration
        assert horizon == want.horizon
        seen.add(name)
    assert len(seen) >= 5, seen


def test_the_observed_rate_is_outcome_observed_rate():
    kernels._jit()
    rng = np.random.default_rng(6)
    T = 120
    fe = np.exp(rng.normal(0, 1, (300, 1)) + np.cumsum(rng.normal(-0.05, 0.3, (300, T)), axis=1))
    fe[rng.random(fe.shape) < 0.02] = np.nan
    end = rng.integers(1, T + 1, 300)
    lo, hi = 1e-3, 5.0
    rate, a, b = observed_rate(fe, 0.04, end, lo, hi)
    band = np.zeros(T, dtype=bool)
    for i in range(300):
        r, s, e = kernels._observed_rate(fe[i].copy(), int(end[i]), lo, hi, RATE_GROWTH, 0.04, band)
        assert (s, e) == (a[i], b[i])
        assert (math.isnan(r) and math.isnan(rate[i])) or math.isclose(r, rate[i], rel_tol=1e-9,
                                                                        abs_tol=1e-9)  # fmt: skip
    assert np.isfinite(rate).sum() > 100 and np.isnan(rate).sum() > 10


def test_a_degenerate_layout_is_refused_as_by_the_oracle():
    X = np.c_[np.linspace(-0.1, 0.1, 4), np.zeros(4), np.full(4, 0.8)]  # collinear
    kw = settings(NEVER, "desired")
    with pytest.raises(DegenerateLayoutError):
        servo_batch(X, np.full(4, 0.8), np.eye(4), **kw)
    with pytest.raises(DegenerateLayoutError):
        kernels.servo_batch_kernel(X, np.full(4, 0.8), np.eye(4), **kw)


def test_numba_is_imported_only_by_a_kernel():
    code = (
        "import sys, controllers.kernels, controllers.batch, scenarios.core.runner, "
        "scenarios.core.run_files, sim.free_camera; assert 'numba' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def _generic_and_kernel(scn, depth_ratio=None):
    from scenarios.core.runner import RunOptions, run
    from scenarios.paper import common as pc

    res = run(scn, RunOptions())
    X, zh, T0 = pc.batch_problem(scn)
    one = kernels.servo_single_kernel(
        X, zh, T0, **pc.batch_settings(scn), depth_ratio=depth_ratio, integrator=scn.integrator
    )
    return res.result, one


@pytest.mark.parametrize("choice", LAWS)
def test_the_single_kernel_is_the_generic_loop(choice):
    """One free-camera run (the paper's stable case, which converges and is decided at its
    horizon or early): the same outcome, iterations, reached iteration, horizon and observed
    rate as the one servo loop, the same ‖p − p*‖ series and camera path."""
    from dataclasses import replace

    from scenarios.paper import common as pc

    r, one = _generic_and_kernel(replace(pc.free_paper("stable", steps=1500), choice=choice))
    st = r.state
    assert (one.outcome, one.outcome_iteration) == (r.outcome, r.outcome_iteration)
    assert one.iterations == r.trace.iterations
    assert one.batch.reached_iteration[0] == st.reached_iteration
    assert one.batch.horizon[0] == st.horizon
    assert one.batch.decide_steps[0] == r.setup.rule.decide_steps
    assert math.isclose(one.batch.observed_rate[0], st.observed_rate, rel_tol=RATE_RTOL)
    assert close(one.feature_error_px, r.trace.feature_error_px, RTOL)
    assert np.abs(one.positions - r.trace.translation_error).max() < 1e-12


@pytest.mark.parametrize("integrator", ["exp", "first_order"])
def test_the_single_kernel_runs_the_peer_problem(integrator):
    """The peer benchmark's problem (CURRENT L̂ with the true depths, λ = 0.1 per iteration,
    Δt = 1) with either pose update: the generic loop's path to 1e-12 m."""
    from scenarios.bench.peer import our_scenario

    r, one = _generic_and_kernel(our_scenario(60, integrator), depth_ratio=np.ones(6))
    assert one.iterations == r.trace.iterations == 61
    assert np.abs(one.positions - r.trace.translation_error).max() < 1e-12


def test_the_normal_equations_are_least_squares():
    """The kernel's 6×6 LDLᵀ solve gives controllers.interaction.least_squares's e to 1e-12 on
    well-conditioned interaction matrices, and refuses a rank-deficient one as it does."""
    from controllers.interaction import interaction_matrix, least_squares

    kernels._jit()
    rng = np.random.default_rng(8)
    C, e = np.zeros((6, 6)), np.zeros(6)
    for n in (3, 4, 8, 16):
        for _ in range(20):
            s = rng.uniform(-0.3, 0.3, (n, 2))
            L = interaction_matrix(s, rng.uniform(0.5, 1.5, n))
            r = rng.normal(0, 0.01, 2 * n)
            if np.linalg.cond(L) > 1e3:
                continue
            assert kernels._ldl_solve(L.T @ L, L.T @ r, C, e)
            want = least_squares(L, r)
            assert np.allclose(e, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    s = np.c_[np.linspace(-0.2, 0.2, 4), np.zeros(4)]  # collinear: rank deficient
    L = interaction_matrix(s, np.ones(4))
    assert not kernels._ldl_solve(L.T @ L, L.T @ np.ones(8), C, e)
