"""The one servo loop (controllers/servo.py) and its seams, on the free-flying camera rig."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controllers.batch import servo_batch
from controllers.camera import Intrinsics
from controllers.depth import ConstantDepth, ExactDepth, as_depth_source
from controllers.errors import ConfigurationError, InvalidInputError
from controllers.ibvs import InteractionChoice, LawConfig
from controllers.lie import offset_pose
from controllers.outcome import (
    MonitorSample,
    MonitorState,
    Outcome,
    OutcomeCriteria,
    OutcomeRule,
    classify_series,
    update,
)
from controllers.sensors import IdealSensor, with_noise
from controllers.servo import prepare, run_servo, servo
from sim.free_camera import FreeCamera

K = Intrinsics.from_fovy(60.0, 640, 480)
SQUARE = np.array([[-0.1, -0.1, 1.0], [0.1, -0.1, 1.0], [0.1, 0.1, 1.0], [-0.1, 0.1, 1.0]])
PAPERISH = (
    np.array([0.91, 0.83, 0.87, 0.86, 0.91, 0.89])[:, None]
    * np.c_[
        [[0.2, 0.15], [0.25, -0.14], [-0.3, -0.2], [-0.25, 0.22], [-0.05, -0.07], [0, 0.01]],
        np.ones(6),
    ]
)
CRIT = OutcomeCriteria(max_iterations=3000, max_translation=5.0)


def rig(points=SQUARE, dt=0.05, integrator="exp"):
    return FreeCamera(points, K, 640, 480, dt, integrator)


def start(t=(0.0, 0.0, 0.0), deg=(0.0, 0.0, 0.0)):
    return offset_pose(np.eye(4), np.asarray(t, float), np.radians(deg))


def go(choice, T0, depth=None, points=SQUARE, crit=CRIT, **kw):
    return run_servo(
        rig(points),
        kw.pop("sensor", IdealSensor()),
        ExactDepth() if depth is None else depth,
        LawConfig(choice, 1.0),
        OutcomeRule(crit),
        np.eye(4),
        T0,
        **kw,
    )


@pytest.mark.parametrize("angle", [30.0, 60.0, 90.0, 120.0])
def test_current_law_retreats_along_the_optical_axis_for_a_pure_rotation(angle):
    """The classic behaviour of CURRENT L̂ (Chaumette 1998): a rotation about the optical axis
    makes the camera move backwards, the more so the larger the angle; DESIRED moves forwards,
    MEAN (½(L* + L)) rotates nearly in place."""
    cur = go("current", start(deg=(0, 0, angle)))
    des = go("desired", start(deg=(0, 0, angle)))
    assert cur.outcome is Outcome.CONVERGED and des.outcome is Outcome.CONVERGED
    retreat = -cur.trace.translation_error[:, 2].min()
    advance = des.trace.translation_error[:, 2].max()
    assert retreat > 0.2 * (1 - math.cos(math.radians(angle)))  # metres, grows with the angle
    assert -cur.trace.translation_error[:, 2].max() < 1e-9  # never forwards
    assert advance > 0.01 and des.trace.translation_error[:, 2].min() > -1e-9


def test_retreat_grows_with_the_angle():
    retreats = [
        -go("current", start(deg=(0, 0, a))).trace.translation_error[:, 2].min()
        for a in (30.0, 60.0, 90.0, 120.0, 150.0)
    ]
    assert np.all(np.diff(retreats) > 0), retreats
    assert retreats[-1] > 2.0  # metres: the camera backs off far at 150°


def test_mean_law_is_singular_for_a_square_at_90_degrees_and_says_so():
    """½(L(s*) + L(s)) of a square turned by 90° is rank deficient: the law cannot be evaluated
    — a named outcome with the reason, not 'diverged'."""
    res = go("mean", start(deg=(0, 0, 90)))
    assert res.outcome is Outcome.LAW_UNDEFINED and res.outcome_iteration == 0
    assert res.trace.iterations == 1
    ok = go("mean", start(deg=(0, 0, 60)))
    assert ok.outcome is Outcome.CONVERGED
    assert np.abs(ok.trace.translation_error).max() < 1e-3  # nearly a pure rotation


def test_a_plain_callable_is_a_depth_model():
    res = go("current", start((0.01, -0.01, 0.02), (2, -3, 10)), depth=lambda s, z: 0.9 * z)
    assert res.outcome is Outcome.CONVERGED
    assert res.setup.depth_description == "<lambda>"
    np.testing.assert_allclose(res.trace.z_hat[-1], 0.9 * res.trace.depths[-1])


def test_a_depth_model_that_breaks_midway_ends_law_undefined_with_its_message():
    s_star = SQUARE[:, :2] / SQUARE[:, 2:]

    def model(s, z):  # fine at s*, nonsense elsewhere
        return z if np.allclose(s, s_star) else -z

    res = go("current", start(deg=(0, 0, 10)), depth=model)
    assert res.outcome is Outcome.LAW_UNDEFINED and res.outcome_iteration == 0
    assert "NonPositiveDepthError" in res.error  # the reason, in the result and the summary


def test_bad_depth_models_are_refused_before_moving():
    with pytest.raises(InvalidInputError, match="depth model"):
        as_depth_source(0.9)
    with pytest.raises(ConfigurationError, match="ẑ"):
        go("desired", start(), depth=lambda s, z: -z)


def test_target_not_in_view_at_the_desired_pose_is_a_configuration_error():
    T = np.eye(4)
    T[0, 3] = 2.0
    with pytest.raises(ConfigurationError, match="not fully in view"):
        prepare(rig(), IdealSensor(), ExactDepth(), LawConfig(), OutcomeRule(CRIT), T, T)


class Spy:
    def __init__(self, raise_at=None, exc=KeyboardInterrupt):
        self.started, self.steps, self.ended, self.raise_at, self.exc = (
            False,
            0,
            None,
            raise_at,
            exc,
        )

    def start(self, setup):
        self.started = True

    def step(self, rec):
        self.steps += 1
        if rec.iteration == self.raise_at:
            raise self.exc("stop")

    def end(self, result):
        self.ended = result


def test_ctrl_c_ends_interrupted_and_every_observer_is_closed():
    a, b = Spy(raise_at=5), Spy()
    res = go("desired", start(deg=(0, 0, 30)), depth=ConstantDepth(1.0), observers=(a, b))
    assert res.outcome is Outcome.INTERRUPTED and res.error == "interrupted"
    assert a.ended is res and b.ended is res and b.steps == 5
    assert res.trace.iterations == 6  # the interrupted step is in the trace


def test_a_bug_in_an_observer_propagates_after_closing_every_observer():
    a, b = Spy(raise_at=3, exc=RuntimeError), Spy()
    with pytest.raises(RuntimeError):
        go("desired", start(deg=(0, 0, 30)), observers=(a, b))
    assert b.ended is not None and b.ended.trace.iterations == 4


class BrokenRig(FreeCamera):
    def advance(self, command, image=False):
        if self._time > 0.1:
            raise ConfigurationError("the rig broke")
        return super().advance(command, image)


def test_a_project_error_in_the_rig_ends_the_run_as_error():
    r = BrokenRig(SQUARE, K, 640, 480, 0.05)
    res = run_servo(
        r,
        IdealSensor(),
        ExactDepth(),
        LawConfig(),
        OutcomeRule(CRIT),
        np.eye(4),
        start(deg=(0, 0, 5)),
    )
    assert res.outcome is Outcome.ERROR and "the rig broke" in res.error


def test_noise_is_seeded_and_teaching_is_noise_free():
    sensor = with_noise(IdealSensor(), 1.0)
    kw = dict(depth=ConstantDepth(1.0), sensor=sensor, crit=OutcomeCriteria(max_iterations=200))
    a = go("desired", start(deg=(0, 0, 5)), seed=4, **kw)
    b = go("desired", start(deg=(0, 0, 5)), seed=4, **kw)
    c = go("desired", start(deg=(0, 0, 5)), seed=5, **kw)
    np.testing.assert_array_equal(a.trace.pixels, b.trace.pixels)
    assert not np.array_equal(a.trace.pixels, c.trace.pixels)
    np.testing.assert_array_equal(a.setup.p_star, a.setup.p_star_exact)  # taught without noise


def test_every_step_is_timed_including_the_last():
    res = go("desired", start(deg=(0, 0, 5)))
    assert res.timings["measure_ms_per_step"] > 0 and res.timings["judge_ms_per_step"] > 0
    assert res.timings["loop_ms_per_step"] >= res.timings["measure_ms_per_step"]


def test_first_order_integrator_moves_the_path_by_second_order_terms():
    T0 = start((0.02, -0.01, 0.03), (3, -2, 20))
    args = (
        IdealSensor(),
        ExactDepth(),
        LawConfig("current", 1.0),
        OutcomeRule(CRIT),
        np.eye(4),
        T0,
    )
    e = run_servo(rig(), *args)
    f = run_servo(rig(integrator="first_order"), *args)
    assert e.outcome is f.outcome is Outcome.CONVERGED
    n = min(e.iterations, f.iterations)
    gap = np.abs(e.trace.translation_error[:n] - f.trace.translation_error[:n]).max()
    assert 1e-7 < gap < 5e-3


@pytest.mark.parametrize("choice", list(InteractionChoice), ids=lambda c: c.value)
def test_batch_equals_single_runs_for_every_law(choice):
    rng = np.random.default_rng(2)
    B = 6
    ratio = 1 + rng.uniform(-0.1, 0.1, (B, 6))
    z_star = PAPERISH[:, 2]
    T0 = start((-1e-3, -1e-3, -1e-3), (0.5, 1.0, 8.0))
    crit = OutcomeCriteria(max_iterations=400)
    seeds = np.arange(B) + 10
    res = servo_batch(
        PAPERISH,
        ratio * z_star,
        T0,
        K,
        640,
        480,
        lam=5.0,
        dt=0.04,
        criteria=crit,
        choice=choice,
        depth_ratio=ratio,
        noise_px=0.3,
        seeds=seeds,
        check_every=37,
        keep_series=True,
    )
    for b in range(B):
        single = run_servo(
            rig(PAPERISH, dt=0.04),
            with_noise(IdealSensor(), 0.3),
            lambda s, z, g=ratio[b]: g * z,
            LawConfig(choice, 5.0),
            OutcomeRule(crit),
            np.eye(4),
            T0,
            seed=int(seeds[b]),
        )
        assert res.outcomes[b] is single.outcome
        assert res.outcome_iteration[b] == single.outcome_iteration
        st = single.state
        assert res.reached_iteration[b] == (
            -1 if st.reached_iteration is None else st.reached_iteration
        )
        assert res.horizon[b] == st.horizon
        assert res.decide_steps[b] == single.setup.rule.decide_steps
        assert (res.rate_window_start[b], res.rate_window_end[b]) == st.rate_window
        assert res.observed_rate[b] == pytest.approx(st.observed_rate, rel=1e-6, nan_ok=True)
        m = single.iterations
        np.testing.assert_allclose(
            res.feature_error_px[b, :m], single.trace.feature_error_px, rtol=1e-7, atol=1e-9
        )
        assert res.max_retreat[b] == pytest.approx(
            -single.trace.translation_error[:, 2].min(), abs=1e-12
        )


def test_windowed_classification_equals_one_pass_and_the_scalar_monitor():
    rng = np.random.default_rng(0)
    B, T = 40, 300
    fe = np.abs(np.cumsum(rng.normal(0, 1, (B, T)), axis=1)) * rng.uniform(0.01, 2, (B, 1))
    te, re = 1e-4 * fe, 1e-4 * fe
    tw = np.abs(rng.normal(0, 1e-6, (B, T)))
    md = np.full((B, T), 0.5)
    vis = rng.random((B, T)) > 0.002
    crit = OutcomeCriteria(feature_tol_px=0.8, dwell=5, twist_dead=1e-6, max_iterations=T)
    whole = classify_series(fe, te, re, tw, md, vis, crit)
    carry, code, it = None, np.full(B, -1), np.full(B, -1)
    for k0 in range(0, T, 23):
        sl = slice(k0, k0 + 23)
        r = classify_series(
            fe[:, sl], te[:, sl], re[:, sl], tw[:, sl], md[:, sl], vis[:, sl], crit, carry
        )
        new = (code < 0) & (r.code >= 0)
        code[new], it[new] = r.code[new], r.iteration[new]
        carry = r.carry
    np.testing.assert_array_equal(code, whole.code)
    np.testing.assert_array_equal(it, whole.iteration)
    for b in range(B):
        st = MonitorState()
        for k in range(T):
            st = update(
                st,
                MonitorSample(k, fe[b, k], te[b, k], re[b, k], tw[b, k], 0.5, bool(vis[b, k])),
                crit,
            )
            if st.outcome is not None:
                break
        assert st.outcome is whole.outcomes()[b] and st.outcome_iteration == whole.iteration[b]


def test_hold_to_end_counts_convergence_only_if_it_lasts():
    crit = OutcomeCriteria(feature_tol_px=1.0, dwell=3, max_iterations=10)
    rule = OutcomeRule(crit, hold_to_end=True)
    st = MonitorState()
    fe = [5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]
    for k, f in enumerate(fe):
        st = rule.update(st, MonitorSample(k, f, 0.0, 0.0, 1.0, 1.0, True))
        if k < 9:
            assert st.outcome is None  # not decided early: convergence must last to the end
    assert st.outcome is Outcome.CONVERGED and st.outcome_iteration == 9
    assert st.reached_iteration == 1
    # flat error: the observed rate is 0, a growing mode cannot be excluded -> not left yet
    assert rule.final(st, len(fe), np.array(fe)).outcome is Outcome.NOT_LEFT_YET
    decaying = np.array([5, *np.geomspace(0.5, 0.4, 9)])
    final = rule.final(st, len(fe), decaying)
    assert final.outcome is Outcome.CONVERGED and final.observed_rate < 0
    st2 = MonitorState()
    for k, f in enumerate([*fe[:-2], 5, 5]):
        st2 = rule.update(st2, MonitorSample(k, f, 0.0, 0.0, 1.0, 1.0, True))
    assert rule.final(st2, 10).outcome is Outcome.ITERATION_CAP


def test_servo_reuses_a_setup_deterministically():
    r = rig()
    setup = prepare(
        r,
        IdealSensor(),
        ConstantDepth(1.0),
        LawConfig("desired", 1.0),
        OutcomeRule(CRIT),
        np.eye(4),
        start(deg=(0, 0, 20)),
    )
    a = servo(r, IdealSensor(), setup)
    b = servo(r, IdealSensor(), setup)
    np.testing.assert_array_equal(a.trace.translation_error, b.trace.translation_error)


def test_depth_sources_see_the_measured_motion_and_observers_their_state():
    """An estimator from a known motion gets the camera's measured motion over each period
    (T_prev_cur from the rig's poses), and its state reaches the observers."""
    seen = []

    class Probe:
        def initial(self, s, z):
            from controllers.depth import DepthState

            return DepthState(z.copy(), memo=0)

        def update(self, state, inp):
            from controllers.depth import DepthState

            seen.append(inp.motion)
            return DepthState(inp.z_true.copy(), memo=state.memo + 1)

        def describe(self):
            return "probe"

    spy = Spy()
    spy.records = []
    spy.step = lambda rec: spy.records.append(rec)
    res = go("current", start(deg=(0, 0, 20)), depth=Probe(), observers=(spy,))
    assert res.outcome is Outcome.CONVERGED
    np.testing.assert_array_equal(seen[0], np.eye(4))
    T = [r.frame.T_world_cam for r in spy.records]
    np.testing.assert_allclose(seen[5], np.linalg.inv(T[4]) @ T[5], atol=1e-12)
    assert [r.depth.memo for r in spy.records[:3]] == [1, 2, 3]


def test_the_setup_holds_the_one_depth_source_the_loop_updates():
    """prepare() keeps the depth source in the setup and servo() updates that one (there is no
    second depth argument that could disagree with it)."""

    class Counting:
        def __init__(self) -> None:
            self.updates = 0

        exact = as_depth_source(ExactDepth())

        def initial(self, s_hat_star, z_star):
            return self.exact.initial(s_hat_star, z_star)

        def update(self, state, inp):
            self.updates += 1
            return self.exact.update(state, inp)

        def describe(self) -> str:
            return "counting exact depths"

    r, source = rig(), Counting()
    crit = OutcomeCriteria(max_iterations=25, max_translation=5.0)
    setup = prepare(
        r,
        IdealSensor(),
        source,
        LawConfig("current", 1.0),
        OutcomeRule(crit),
        np.eye(4),
        start(deg=(0, 0, 10)),
    )
    assert setup.depth is source and setup.depth_description == "counting exact depths"
    res = servo(r, IdealSensor(), setup)
    assert source.updates == res.iterations == 25
