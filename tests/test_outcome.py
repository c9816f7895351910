"""Tests of the run-outcome monitor (controllers/outcome.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.errors import InvalidInputError
from controllers.outcome import (
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeCriteria,
    classify_series,
    finish,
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


def test_converges_after_dwell():
    fe = np.geomspace(10, 0.01, 60)
    st = fold(fe, te=fe * 1e-6, re=fe * 1e-6)
    first_below = int(np.argmax(fe < 0.5))
    assert st.outcome is Outcome.CONVERGED
    assert st.outcome_iteration == first_below + CRIT.dwell - 1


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
