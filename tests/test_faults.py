"""Faults injected at the sensor (dropped frames, occlusion, latency, outliers) and at the rig
(joint-velocity saturation): each does what it says, draws from the run's rng (deterministic
under the seed), says so in Measurement.events, and every run ends with a named outcome."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.errors import ConfigurationError, InvalidInputError
from controllers.outcome import Outcome
from controllers.rig import Frame
from controllers.sensors import (
    DroppedFrames,
    FaultConfig,
    IdealSensor,
    Latency,
    NoisySensor,
    Occlusion,
    Outliers,
    with_faults,
)
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import load_case, scenario_from_dict

N = 6


def _frame(k: int) -> Frame:
    pixels = np.c_[np.arange(N) * 10.0 + k, np.full(N, 100.0 + k)]
    return Frame(k * 0.02, np.eye(4), np.c_[pixels, np.ones(N)], pixels, np.ones(N, bool))


def _drive(sensor, steps: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    prev = sensor.teach(_frame(0))
    out = []
    for k in range(1, steps + 1):
        prev = sensor.measure(_frame(k), prev, rng)
        out.append(prev)
    return out


def test_dropped_frames_repeat_the_last_measurement():
    ms = _drive(DroppedFrames(IdealSensor(), 1.0), 3)
    for m in ms:  # every frame dropped: the taught points, again and again
        np.testing.assert_array_equal(m.pixels, _frame(0).pixels)
        assert m.events == ("dropped_frame",) and m.complete
    clean = _drive(DroppedFrames(IdealSensor(), 0.0), 3)
    np.testing.assert_array_equal(clean[-1].pixels, _frame(3).pixels)
    assert clean[-1].events == ()


def test_occlusion_hides_one_dot_for_k_frames():
    ms = _drive(Occlusion(IdealSensor(), 1.0, frames=3), 7)
    hidden = [np.flatnonzero(~m.seen).tolist() for m in ms]
    assert all(len(h) == 1 for h in hidden)
    assert hidden[0] == hidden[1] == hidden[2]  # the same dot for 3 frames
    dot = hidden[0][0]
    assert np.isnan(ms[0].pixels[dot]).all() and ms[0].events == (f"occluded:{dot}",)
    assert not ms[0].complete


def test_latency_delivers_the_previous_frame():
    ms = _drive(Latency(IdealSensor()), 4)
    assert ms[0].events == ()  # nothing earlier at the first frame
    np.testing.assert_array_equal(ms[0].pixels, _frame(1).pixels)
    for k in range(1, 4):
        np.testing.assert_array_equal(ms[k].pixels, _frame(k).pixels)
        assert ms[k].events == ("latency",)


def test_outliers_move_detections_by_the_magnitude():
    ms = _drive(Outliers(IdealSensor(), 1.0, 3.0), 2)
    d = np.linalg.norm(ms[0].pixels - _frame(1).pixels, axis=1)
    np.testing.assert_allclose(d, 3.0)
    assert ms[0].events == tuple(f"outlier:{i}" for i in range(N)) and ms[0].complete


def test_faults_compose_and_are_deterministic_under_the_seed():
    cfg = FaultConfig(drop_rate=0.3, occlusion_rate=0.1, latency_frames=1, outlier_rate=0.2)
    sensor = with_faults(NoisySensor(IdealSensor(), 0.5), cfg)
    a, b, c = _drive(sensor, 40, 1), _drive(sensor, 40, 1), _drive(sensor, 40, 2)
    ev = [m.events for m in a]
    assert ev == [m.events for m in b] and ev != [m.events for m in c]
    kinds = {e.split(":")[0] for m in a for e in m.events}
    assert kinds == {"dropped_frame", "occluded", "latency", "outlier"}


@pytest.mark.parametrize(
    "kw",
    [
        {"drop_rate": 1.5},
        {"drop_rate": -0.1},
        {"outlier_rate": float("nan")},
        {"latency_frames": 2},
        {"occlusion_frames": 0},
        {"outlier_px": -1.0},
        {"joint_velocity_limit": 0.0},
        {"drop_rate": "a"},
    ],
)
def test_bad_fault_options_are_refused(kw):
    with pytest.raises(InvalidInputError):
        FaultConfig(**kw)


# --- runs: a named outcome, or recovery ------------------------------------------------------
@pytest.mark.parametrize(
    "faults, outcomes",
    [
        (FaultConfig(drop_rate=0.3), {Outcome.CONVERGED}),
        (FaultConfig(latency_frames=1), {Outcome.CONVERGED}),
        (FaultConfig(outlier_rate=0.05, outlier_px=3.0), set(Outcome)),
        (FaultConfig(occlusion_rate=0.2, occlusion_frames=3), {Outcome.FEATURES_LOST}),
    ],
    ids=["drop", "latency", "outliers", "occlusion"],
)
def test_faulty_runs_end_with_a_named_outcome(tmp_path, faults, outcomes):
    scn = dataclasses.replace(load_case("free_paper_stable"), faults=faults, steps=400)
    res = run(scn, RunOptions(out=tmp_path, record=False, seed=3))
    assert res.outcome in outcomes, res.result.reason
    events = res.summary["fault_events"]
    assert events and all(v["count"] >= 1 for v in events.values())
    assert res.summary["faults"] == faults.to_dict()


def test_faults_section_of_a_scenario_file():
    import tomllib

    from scenarios.core.scenario_file import case_path

    data = tomllib.loads(case_path("free_paper_stable").read_text())
    data["faults"] = {"drop_rate": 0.1, "latency_frames": 1, "outlier_px": 2.0}
    scn = scenario_from_dict(data, "x.toml")
    assert scn.faults == FaultConfig(drop_rate=0.1, latency_frames=1, outlier_px=2.0)
    for bad, said in (
        ({"drop_rate": 2}, "faults.drop_rate = 2"),
        ({"latency_frames": 3}, "faults.latency_frames = 3"),
        ({"bogus": 1}, "faults.bogus: unknown key"),
        ({"joint_velocity_limit_rad_s": 1.0}, 'world = "panda"'),
    ):
        data["faults"] = bad
        with pytest.raises(ConfigurationError, match=said):
            scenario_from_dict(data, "x.toml")


def test_joint_velocity_saturation_at_the_panda_rig(tmp_path):
    scn = load_case("paper_stable")
    limit = 0.02
    slow = dataclasses.replace(scn, faults=FaultConfig(joint_velocity_limit=limit), steps=30)
    res = run(slow, RunOptions(out=tmp_path, record=False, ideal_features=True))
    qdot = res.trace.actuation
    assert qdot.shape[1] == 7 and np.max(np.abs(qdot)) <= limit + 1e-12
    assert np.any(np.isclose(np.abs(qdot), limit))  # it did saturate
    assert isinstance(res.outcome, Outcome)
