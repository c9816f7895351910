"""Tests of the run-outcome monitor (controllers/outcome.py)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from controllers.errors import InvalidInputError
from controllers.outcome import (
    RESOLUTION_PX,
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeCriteria,
    OutcomeRule,
    classify_series,
    explain,
    finish,
    observed_stable,
    update,
)

CRIT = OutcomeCriteria(feature_tol_px=0.5, dwell=5, twist_dead=1e-6, max_iterations=100)


def fold(fe, te=None, re=None, tw=None, md=None, vis=None, criteria=CRIT):
    T = len(fe)
    te = np.zeros(T) if te is None else te
    re = np.zeros(T) if re is None else re
    tw = np.full(T, 1e-3) if tw is None else tw
    md = np.ones(T) if md is None else md
    vis = np.ones(T, bool) if vis is None else vis
    st = MonitorState()
    for k in range(T):
        st = update(
            st,
            MonitorSample(k, fe[k], te[k], re[k], tw[k], md[k], bool(vis[k])),
            criteria,
        )
    return st


def fold_rule(fe, rule, te=None):
    st = MonitorState()
    te = np.zeros(len(fe)) if te is None else te
    for k in range(len(fe)):
        st = rule.update(st, MonitorSample(k, fe[k], te[k], te[k], 1e-3, 1.0, True))
        if st.outcome is not None:
            break
    return rule.final(st, st.iterations, np.asarray(fe)[: st.iterations])


def test_converges_early_below_what_the_horizon_could_reveal():
    fe = np.geomspace(10, 1e-11, 80)
    st = fold(fe, te=fe * 1e-6, re=fe * 1e-6)
    first = int(np.argmax(fe < RESOLUTION_PX))
    assert st.outcome is Outcome.CONVERGED and st.outcome_iteration == first
    assert st.reached_iteration == int(np.argmax(fe < 0.5))


def test_converges_at_the_horizon_that_the_prediction_sets():
    """A slow stable run (‖p − p*‖ shrinks 2 % a step) is judged N + dwell steps after it
    first reached the goal, with N from its predicted rate, and comes out converged."""
    dt, gain = 0.04, 5.0
    mu = np.array([-0.1, -1.0, -1.0, -1.0, -1.0, -1.0])  # slow dominant mode of Q
    rule = OutcomeRule(replace(CRIT, max_iterations=5000)).with_prediction(mu, gain, dt)
    n = rule.decide_steps
    assert n == int(np.ceil(np.log(CRIT.decide_factor) / abs(np.log(1 - gain * dt * 0.1))))
    fe = 2.0 * (1 - gain * dt * 0.1) ** np.arange(5000)
    st = fold_rule(fe, rule)
    reached = int(np.argmax(fe < 0.5))
    assert st.outcome is Outcome.CONVERGED, explain(st, rule.criteria)
    assert st.outcome_iteration == reached + n + CRIT.dwell - 1
    assert st.observed_rate == pytest.approx(np.log(1 - gain * dt * 0.1) / dt, rel=1e-9)
    # the same run with a cap before it reached the goal: undecided, not converged
    short = OutcomeRule(replace(CRIT, max_iterations=reached - 5)).with_prediction(mu, gain, dt)
    assert fold_rule(fe, short).outcome is Outcome.ITERATION_CAP


def test_an_unstable_run_sitting_within_tolerance_is_not_converged():
    """Predicted unstable, started tiny: within tolerance at its horizon, its error grows
    (a slow positive rate): it has not left yet — never converged."""
    dt, gain = 0.04, 5.0
    mu = np.array([0.01, -1.0, -1.0, -1.0, -1.0, -1.0])
    rule = OutcomeRule(replace(CRIT, max_iterations=20000)).with_prediction(mu, gain, dt)
    growth = 1 + gain * dt * 0.01
    k = np.arange(20000)
    fe = 1.0 * 0.5**k + 1e-4 * growth**k  # a fast decay, then the unstable mode from 1e-4 px
    fe = np.minimum(fe, 0.4)  # (it never leaves the tolerance within this series)
    st = fold_rule(fe[: rule.decide_steps + 200], rule)
    assert st.outcome is Outcome.NOT_LEFT_YET, explain(st, rule.criteria)
    assert st.observed_rate == pytest.approx(np.log(growth) / dt, rel=1e-6)
    assert not observed_stable(st.outcome)


def test_small_feature_error_with_large_pose_error_is_not_converged():
    fe = np.full(60, 0.1)
    st = fold(fe, te=np.full(60, 0.01))  # 1 cm from the goal: not converged
    assert st.outcome is not Outcome.CONVERGED


def test_local_minimum_vs_converged():
    # twist dies while the feature error stays at 7 px: spurious equilibrium, not convergence
    T = 50
    fe = np.concatenate([np.linspace(10, 7, 20), np.full(T - 20, 7.0)])
    tw = np.concatenate([np.full(20, 1e-2), np.full(T - 20, 1e-9)])
    st = fold(fe, tw=tw)
    assert st.outcome is Outcome.LOCAL_MINIMUM
    assert st.outcome_iteration == 20 + CRIT.dwell - 1


def test_diverged_on_growth_over_minimum():
    fe = np.concatenate([np.geomspace(10, 0.8, 30), np.geomspace(0.8, 1e4, 40)])
    st = fold(fe)
    assert st.outcome is Outcome.DIVERGED
    k = st.outcome_iteration
    assert fe[k] > 50 and fe[k - 1] <= 50  # floor 50 px > 50 × 0.8 px
    assert st.min_feature_error_px == pytest.approx(0.8)


def test_features_lost_has_priority():
    fe = np.full(20, 3.0)
    md = np.ones(20)
    md[7] = 0.01
    assert fold(fe, md=md).outcome_iteration == 7
    assert fold(fe, md=md).outcome is Outcome.FEATURES_LOST
    vis = np.ones(20, bool)
    vis[4] = False
    assert fold(fe, vis=vis).outcome is Outcome.FEATURES_LOST


def test_iteration_cap_and_frozen_after_outcome():
    fe = np.full(150, 3.0)
    st = fold(fe)
    assert st.outcome is Outcome.ITERATION_CAP and st.outcome_iteration == 99
    assert st.iterations == 100  # further samples are ignored
    assert finish(st, Outcome.JOINT_LIMIT, 120) is st
    st2 = finish(MonitorState(), Outcome.SINGULAR, 3)
    assert st2.outcome is Outcome.SINGULAR and st2.outcome_iteration == 3


def test_nan_is_diverged():
    fe = np.array([3.0, 2.0, math.nan, 1.0])
    st = fold(fe)
    assert st.outcome is Outcome.DIVERGED and st.outcome_iteration == 2


def test_series_matches_fold():
    rng = np.random.default_rng(0)
    B, T = 40, 120
    cases = []
    for b in range(B):
        kind = b % 4
        if kind == 0:
            fe = np.geomspace(10, 1e-3, T)
        elif kind == 1:
            fe = np.concatenate([np.geomspace(10, 0.3, 40), np.geomspace(0.3, 1e4, T - 40)])
        elif kind == 2:
            fe = np.full(T, 5.0)
        else:
            fe = rng.uniform(0.1, 3, T)
        tw = np.where(rng.random(T) < 0.7, 1e-9, 1e-2) if kind == 3 else np.full(T, 1e-3)
        md = np.where(rng.random(T) < 0.01, 0.0, 1.0)
        cases.append((fe, tw, md))
    fe = np.array([c[0] for c in cases])
    tw = np.array([c[1] for c in cases])
    md = np.array([c[2] for c in cases])
    te = np.zeros((B, T))
    res = classify_series(fe, te, te, tw, md, np.ones((B, T), bool), CRIT)
    outs = res.outcomes()
    for b in range(B):
        st = fold(fe[b], tw=tw[b], md=md[b])
        assert outs[b] is st.outcome, b
        assert res.iteration[b] == st.outcome_iteration, b


@pytest.mark.parametrize(
    "kw",
    [
        {"feature_tol_px": 0.0},
        {"dwell": 0},
        {"divergence_factor": 1.0},
        {"min_depth": -1.0},
        {"twist_dead": math.nan},
    ],
)
def test_bad_criteria(kw):
    with pytest.raises(InvalidInputError):
        OutcomeCriteria(**kw)


def test_departure_iteration_single_and_batch():
    from controllers.outcome import departure_iteration

    t = np.array([1.0, 0.5, 3.0, 10.5, 20.0])
    assert departure_iteration(t) == 3
    assert departure_iteration(t, factor=2.0) == 2
    assert departure_iteration(np.ones(5)) is None
    np.testing.assert_array_equal(departure_iteration(np.stack([t, np.ones(5)])), [3, -1])


def test_explain_names_the_rule_that_decided():
    """Why a run ended, with the numbers of the rule that fired (not a list of maybes)."""
    from controllers.outcome import MonitorSample, MonitorState, OutcomeCriteria, explain, update

    c = OutcomeCriteria(max_translation=0.3, divergence_floor_px=30.0, max_iterations=50)

    def fold(samples):
        st = MonitorState()
        for k, (fe, te) in enumerate(samples):
            st = update(st, MonitorSample(k, fe, te, 0.0, 1.0, 1.0, True), c)
        return st

    far = fold([(5.0, 0.01), (0.1, 0.01), (12.0, 0.31)])
    assert far.outcome is Outcome.DIVERGED
    assert "310 mm from the goal (> 300 mm)" in explain(far, c)
    grew = fold([(5.0, 0.01), (0.1, 0.01), (40.0, 0.05)])
    assert grew.outcome is Outcome.DIVERGED
    assert "‖p − p*‖ = 40 px: > 50 × its minimum 0.1 px and > 30 px" in explain(grew, c)
    cap = fold([(5.0, 0.01)] * 50)
    assert cap.outcome is Outcome.ITERATION_CAP and "undecided after 50 steps" in explain(cap, c)


@pytest.mark.parametrize("hold", [False, True])
def test_the_vectorized_fold_equals_the_sample_fold_with_horizons(hold):
    """classify_series, window by window with its carry and per-run N, gives the outcome,
    iteration, reached iteration and horizon of folding update sample by sample."""
    rng = np.random.default_rng(7)
    B, T = 40, 300
    crit = OutcomeCriteria(feature_tol_px=0.5, dwell=4, max_iterations=T, decide_factor=100.0)
    rate = rng.uniform(-0.08, 0.03, (B, 1))
    fe = rng.uniform(0.5, 3.0, (B, 1)) * np.exp(rate * np.arange(T)) * rng.uniform(0.9, 1.1, (B, T))
    te = np.zeros((B, T))
    tw = np.full((B, T), 1e-3)
    md = np.ones((B, T))
    vis = np.ones((B, T), bool)
    n_dec = rng.integers(-1, 120, B)
    carry, codes, its = None, np.full(B, -1), np.full(B, -1)
    reached, horizon = None, None
    for a in range(0, T, 64):
        sl = slice(a, a + 64)
        res = classify_series(
            fe[:, sl],
            te[:, sl],
            te[:, sl],
            tw[:, sl],
            md[:, sl],
            vis[:, sl],
            crit,
            carry,
            n_dec,
            hold,
        )
        live = codes < 0  # undecided before this window
        new = live & (res.code >= 0)
        codes[new], its[new] = res.code[new], res.iteration[new]
        reached = res.reached if reached is None else np.where(live, res.reached, reached)
        horizon = res.horizon if horizon is None else np.where(live, res.horizon, horizon)
        carry = res.carry
    members = list(Outcome)
    for b in range(B):
        st = MonitorState()
        for k in range(T):
            st = update(
                st, MonitorSample(k, fe[b, k], 0.0, 0.0, 1e-3, 1.0, True), crit, int(n_dec[b]), hold
            )
            if st.outcome is not None:
                break
        assert members[codes[b]] is st.outcome and its[b] == st.outcome_iteration, b
        assert reached[b] == (-1 if st.reached_iteration is None else st.reached_iteration)
        assert horizon[b] == st.horizon


def test_the_observed_rate_of_a_batch_is_the_rate_of_each_run():
    from controllers.outcome import observed_rate

    rng = np.random.default_rng(3)
    B, T = 12, 400
    k = np.arange(T)
    fe = np.exp(rng.uniform(-0.05, 0.01, (B, 1)) * k) * rng.uniform(0.5, 4, (B, 1))
    fe += 1e-3 * np.exp(-0.3 * k)
    end = rng.integers(50, T, B)
    rate, a, b = observed_rate(fe, 0.04, end, 5e-5, 5.0)
    for i in range(B):
        r1, a1, b1 = observed_rate(fe[i, : end[i]], 0.04, end[i], 5e-5, 5.0)
        assert (a1[0], b1[0]) == (a[i], b[i])
        assert r1[0] == pytest.approx(rate[i], rel=1e-12, nan_ok=True)
    # a pure exponential: the slope exactly
    r, _, _ = observed_rate(2.0 * 0.99**k, 0.04, T, 1e-6, 5.0)
    assert r[0] == pytest.approx(np.log(0.99) / 0.04, rel=1e-10)
    # nothing in the band: not measurable
    r, a, _ = observed_rate(np.full(T, 1e-9), 0.04, T, 1e-6, 5.0)
    assert np.isnan(r[0]) and a[0] == -1


def test_a_slow_decay_with_a_dead_twist_is_not_a_local_minimum():
    """The twist is below twist_dead, but ‖p − p*‖ still shrinks 1 % a step (more than
    STALL_PROGRESS over the dwell): a slow mode decaying towards s*, not a stall; flat, it is."""
    from controllers.outcome import STALL_PROGRESS

    T = 60
    tw = np.full(T, 1e-9)
    decaying = 5.0 * 0.99 ** np.arange(T)
    assert (1 - 0.99 ** (CRIT.dwell - 1)) > STALL_PROGRESS
    st = fold(decaying, tw=tw)
    assert st.outcome is not Outcome.LOCAL_MINIMUM
    flat = np.full(T, 5.0)
    st = fold(flat, tw=tw)
    assert st.outcome is Outcome.LOCAL_MINIMUM and st.outcome_iteration == CRIT.dwell - 1


def test_a_run_that_left_the_goal_by_its_horizon_runs_on_to_its_fate():
    """Reached the goal, then a growing mode took it out of tolerance before the horizon:
    the horizon decides nothing; the run goes on until it diverges (not iteration_cap)."""
    rule = OutcomeRule(replace(CRIT, max_iterations=400), decide_steps=6)
    k = np.arange(400)
    fe = 2.0 * 0.5**k + 1e-3 * 2.0**k  # reached at k = 3, out again at k = 9, horizon 14
    st = fold_rule(fe, rule)
    assert st.reached_iteration is not None and st.reached_iteration < 20
    assert st.outcome is Outcome.DIVERGED and st.outcome_iteration > st.horizon
