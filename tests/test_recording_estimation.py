"""Certify-then-servo in the one recording and layout: an exploration's steps, the depth
estimates with their certified intervals, the certificate, the events, then the servo at its
step offset; the blueprint has the estimation plots only when the run has an estimation phase."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.depth import ExplicitDepth
from controllers.errors import ConfigurationError
from controllers.outcome import Outcome
from controllers.servo import prepare, servo
from scenarios.core.plan import make_plan
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case
from scenarios.recording import (
    BOUND_DRAW_MAX,
    Ending,
    Recorder,
    RecorderSetup,
    StepLog,
    blueprint_views,
    certified_interval,
    entity_paths,
    read_component,
    recorder_observer,
    run_events,
)

EXPLORATION = 8  # steps of the synthetic exploration; the servo starts at this step
ESTIMATES = {  # step → (ẑ (m), relative bounds b, margin, worst bound) of the 6 points
    3: ([0.95, 0.80, 0.70, 1.00, 0.90, 0.85], [0.40, 2.00, 0.30, 0.25, 0.1, 0.2], 0.08, 2.00),
    6: ([0.91, 0.83, 0.87, 0.86, 0.91, 0.89], [0.03, 0.04, 0.02, 0.05, 0.01, 0.02], 0.08, 0.05),
}
TINY = 1e-4  # px: the synthetic exploration's feature error per point and step (below the servo's)
ESTIMATION_VIEWS = {"plots/estimation/depth", "plots/estimation/certificate"}


def _exploration_step(setup, j: int) -> StepLog:
    """Step j of a synthetic exploration: the camera 2 mm per step along x from the start, a
    feature error far below the servo's (so that the servo's closest approach is its own)."""
    T = np.array(setup.T_world_cam_start, float)
    T[:3, 3] += T[:3, 0] * 2e-3 * j
    px = np.asarray(setup.p_star, float) + 3.0 * (j + 1)
    return StepLog(
        iteration=j,
        time=0.04 * j,
        pixels=px,
        seen=np.ones(len(px), bool),
        feature_error_px=np.full(len(px), TINY * (j + 1)),
        twist=np.array([0.05, 0, 0, 0, 0, 0]),
        qdot=np.zeros(0),
        pose_translation=np.array([2e-3 * j, 0.0, 0.0]),
        pose_rotation=np.zeros(3),
        T_world_cam=T,
    )


def _summary(setup, result, exploration=None) -> str:
    return f"# synthetic\n\nprediction stable: {setup.prediction.stable}, result: {result}"


def _record(path, estimation: bool, threaded: bool = True):
    """A free-camera run recorded through the observer: start, an exploration of EXPLORATION
    steps with two estimates and a "certified" event, the offset, then the servo (30 steps at
    most) with another setup (exact depths) whose prediction is logged at the offset."""
    plan = make_plan(load_case("free_paper_unstable"), RunOptions(steps=30))
    plan = dataclasses.replace(plan, estimation=None)
    rig = plan.make_rig()
    setup = prepare(
        rig,
        plan.sensor,
        plan.depth,
        plan.law,
        plan.rule,
        plan.T_world_cam_star,
        plan.T_world_cam_start,
        plan.K_hat,
    )
    obs = recorder_observer(plan, rig, path, 1, threaded, _summary, estimation=estimation)
    obs.start(setup)
    first = obs.recorder
    obs.start(setup)
    assert obs.recorder is first  # start is idempotent
    for j in range(EXPLORATION):
        obs.log_exploration(_exploration_step(setup, j))
        if j in ESTIMATES:
            z_hat, bounds, margin, worst = ESTIMATES[j]
            obs.log_estimate(j, z_hat, bounds, setup.z_star, margin, worst)
    obs.log_event(6, "certified at view 6", "INFO")
    obs.set_offset(EXPLORATION)
    exact = prepare(
        rig,
        plan.sensor,
        ExplicitDepth(tuple(float(z) for z in setup.z_star)),
        plan.law,
        plan.rule,
        plan.T_world_cam_star,
        plan.T_world_cam_start,
        plan.K_hat,
    )
    result = servo(rig, plan.sensor, exact, [obs], seed=0)
    assert obs.recorder is first  # the servo's start kept the recorder
    return setup, exact, result


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("estimation") / "certify_free.rrd"
    setup, exact, result = _record(path, estimation=True)
    return path, setup, exact, result


def _scalars(path, entity: str) -> list[tuple[int, list[float]]]:
    return [(s, v) for s, v in read_component(path, entity, "Scalars:scalars") if s is not None]


def test_estimation_entities_and_camera_path_are_recorded(recorded):
    path, *_ = recorded
    paths = entity_paths(path)
    for ent in ("estimate", "low", "high", "true"):
        assert f"/plots/estimation/depth/{ent}" in paths
    for ent in ("margin", "worst_bound"):
        assert f"/plots/estimation/certificate/{ent}" in paths
    assert {"/world/camera_path", "/events", "/plots/feature_error/norm"} <= paths
    strips = read_component(path, "/world/camera_path", "LineStrips3D:strips")
    assert strips and len(strips[-1][1][0]) <= 120  # thinned like the image trails


def test_servo_steps_are_logged_after_the_exploration(recorded):
    path, _, _, result = recorded
    norms = _scalars(path, "/plots/feature_error/norm")
    n = result.iterations
    assert [s for s, _ in norms] == list(range(EXPLORATION)) + list(
        range(EXPLORATION, EXPLORATION + n)
    )
    explored = [v[0] for s, v in norms if s < EXPLORATION]
    n_points = len(ESTIMATES[3][0])
    expected = [np.sqrt(n_points) * TINY * (j + 1) for j in range(EXPLORATION)]
    np.testing.assert_allclose(explored, expected, rtol=1e-6)
    served = np.array([v[0] for s, v in norms if s >= EXPLORATION])
    np.testing.assert_allclose(served, result.trace.feature_error_px, rtol=1e-6)
    # the camera pose of servo iteration k at step EXPLORATION + k
    tr = read_component(path, "/world/camera", "Transform3D:translation")
    by_step = {s: np.asarray(v[0]) for s, v in tr if s is not None}
    assert set(range(EXPLORATION + n)) <= set(by_step)
    start = np.asarray(result.setup.T_world_cam_start)[:3, 3]
    np.testing.assert_allclose(by_step[EXPLORATION], start, atol=1e-9)
    assert not np.allclose(by_step[EXPLORATION - 1], start)  # the exploration moved away


def test_estimates_read_back_as_logged(recorded):
    path, setup, _, _ = recorded
    steps = sorted(ESTIMATES)
    est = dict(_scalars(path, "/plots/estimation/depth/estimate"))
    low = dict(_scalars(path, "/plots/estimation/depth/low"))
    high = dict(_scalars(path, "/plots/estimation/depth/high"))
    assert sorted(est) == sorted(low) == sorted(high) == steps
    for k in steps:
        z, b = np.array(ESTIMATES[k][0]), np.array(ESTIMATES[k][1])
        np.testing.assert_allclose(est[k], z)
        bc = np.minimum(b, BOUND_DRAW_MAX)  # the bound of 2.0 is drawn at BOUND_DRAW_MAX
        np.testing.assert_allclose(low[k], z / (1 + bc))
        np.testing.assert_allclose(high[k], z / (1 - bc))
        np.testing.assert_allclose(certified_interval(z, b), (low[k], high[k]))
    truth = _scalars(path, "/plots/estimation/depth/true")
    assert [s for s, _ in truth] == steps
    np.testing.assert_allclose(truth[0][1], setup.z_star)
    margin = _scalars(path, "/plots/estimation/certificate/margin")
    worst = _scalars(path, "/plots/estimation/certificate/worst_bound")
    assert margin == [(3, [0.08]), (6, [0.08])]
    assert [s for s, _ in worst] == steps
    np.testing.assert_allclose([v[0] for _, v in worst], [1.0, 0.05])  # 2.0 drawn at 1


def test_events_are_at_their_steps(recorded):
    path, setup, exact, result = recorded
    events = [(s, t[0]) for s, t in read_component(path, "/events", "TextLog:text")]
    assert events[0][0] == 0 and events[0][1].startswith("prediction: UNSTABLE")  # the guess
    assert (6, "certified at view 6") in events
    assert exact.prediction.stable and not setup.prediction.stable
    # the servo's own prediction (exact depths) at its first step
    assert [t.split(" (")[0] for s, t in events if s == EXPLORATION] == ["prediction: STABLE"]
    k = result.outcome_iteration
    assert (
        EXPLORATION + k,
        f"outcome: {result.outcome.value} at step {EXPLORATION + k}: {result.reason}",
    ) in events
    closest = [s for s, t in events if t.startswith("closest approach")]
    assert len(closest) == 1 and closest[0] >= EXPLORATION  # the servo's, not the exploration's
    summary = dict(read_component(path, "/summary", "TextDocument:text"))
    assert "stable: False" in summary[0][0] and "stable: True" in summary[EXPLORATION][0]
    levels = dict(read_component(path, "/events", "TextLog:level"))
    assert levels[6] == ["INFO"]


def test_blueprint_has_the_estimation_views_only_when_asked(recorded, tmp_path):
    path, *_ = recorded
    plain = tmp_path / "plain.rrd"
    _record(plain, estimation=False, threaded=False)
    with_est = blueprint_views(path)
    without = blueprint_views(plain)
    assert {o for _, _, o in with_est} >= ESTIMATION_VIEWS
    assert not {o for _, _, o in without} & ESTIMATION_VIEWS
    # the same views otherwise (the eigenvalue plot is named and ranged for two predictions)
    same = [(k, o) for k, _, o in with_est if o not in ESTIMATION_VIEWS]
    assert same == [(k, o) for k, _, o in without]
    eig = {n for _, n, o in with_est if o == "plots/prediction"}
    assert len(eig) == 1 and "the guess, then the certified" in eig.pop()
    # image, 3-D, summary, events and the 7 plots of the free camera
    assert len(without) == 11 and {k for k, _, _ in with_est} == {
        "2D",
        "3D",
        "TextDocument",
        "TextLog",
        "TimeSeries",
    }
    # the same data either way: the estimation plots are a view, not a different recording
    assert "/plots/estimation/depth/estimate" in entity_paths(plain)


def test_offsets_and_levels_are_checked(tmp_path):
    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    setup = RecorderSetup(K, 640, 480, np.zeros((3, 2)), np.ones((3, 3)), np.eye(4), "free_camera")
    with Recorder(tmp_path / "x.rrd", setup, threaded=False) as rec:
        with pytest.raises(ConfigurationError, match="level"):
            rec.log_event(1, "x", "LOUD")
        with pytest.raises(ConfigurationError, match="integer"):
            rec.begin_servo(-1)
        with pytest.raises(ConfigurationError, match="3 depths"):
            rec.log_estimate(1, [1.0, 1.0], [0.1, 0.1], None, 0.1, 0.1)
    plan = make_plan(load_case("free_paper_stable"), RunOptions())
    obs = recorder_observer(plan, None, tmp_path / "y.rrd", 1, False, _summary)
    with pytest.raises(ConfigurationError, match="not started"):
        obs.log_event(0, "too early")
    with pytest.raises(ConfigurationError, match="integer"):
        obs.set_offset(2.5)
    obs.set_offset(4)
    assert obs.offset == 4 and obs.recorder is None


def test_run_events_at_an_offset():
    k = np.arange(50)
    e, t = 30 * 0.9**k, 1e-3 * 0.9**k
    plain = run_events(e, t, Ending(Outcome.CONVERGED, 40, "done"))
    shifted = run_events(e, t, Ending(Outcome.CONVERGED, 40, "done"), offset=17)
    assert [ev.step for ev in shifted] == [ev.step + 17 for ev in plain] == [57, 66]
    assert shifted[0].text == "outcome: converged at step 57: done"
    assert "at step 66" in shifted[1].text and shifted[1].text.startswith("closest approach")


def test_runner_records_certify_then_servo_in_one_file(tmp_path):
    """The one runner's certify-then-servo (on-line filter, ideal features): the exploration's
    steps first, its estimates and the "certified" event, then the servo at the offset."""
    scn = dataclasses.replace(load_case("rescue_online"), steps=60)
    res = run(scn, RunOptions(out=tmp_path, ideal_features=True, record=True))
    ex = res.exploration
    assert ex is not None and ex.certified
    path = res.rrd_path
    assert {o for _, _, o in blueprint_views(path)} >= ESTIMATION_VIEWS
    checks = [c.step for c in ex.checks]
    est = _scalars(path, "/plots/estimation/depth/estimate")
    assert [s for s, _ in est] == checks
    np.testing.assert_allclose(est[-1][1], ex.final.z_hat)
    events = [(s, t[0]) for s, t in read_component(path, "/events", "TextLog:text")]
    assert any(s == checks[-1] and t.startswith("certified at view") for s, t in events)
    norms = _scalars(path, "/plots/feature_error/norm")
    assert [s for s, _ in norms] == list(range(ex.steps + res.iterations))
    served = [v[0] for s, v in norms if s >= ex.steps]
    np.testing.assert_allclose(served, res.trace.feature_error_px, rtol=1e-6)
