"""The rendered-detection floor measured at the goal and the tolerance rule built on it
(scenarios/core/noise_floor.py, issue 15): positive and finite on the rendered Panda, absent for
ideal features, deterministic, reported in the JSON, and the one rule for every file."""

from __future__ import annotations

import dataclasses
import math

import pytest

from controllers.errors import ConfigurationError
from controllers.outcome import OutcomeCriteria
from scenarios.core import plan as plan_module
from scenarios.core.noise_floor import (
    FLOOR_FACTOR,
    NoiseFloor,
    floored_criteria,
    measure_noise_floor,
)
from scenarios.core.plan import RunOptions, build_sensor, make_plan
from scenarios.core.scenario_file import CASES_DIR, case_path, load_case, scenario_from_dict


@pytest.fixture(scope="module")
def rendered_plan():
    return make_plan(load_case("paper_unstable"), RunOptions())


@pytest.mark.render
def test_the_floor_is_positive_and_finite_on_the_rendered_panda(rendered_plan):
    f = rendered_plan.noise_floor
    assert isinstance(f, NoiseFloor)
    for v in (f.feature_px, f.translation_m, f.rotation_rad):
        assert math.isfinite(v) and v > 0
    # the paper layout is ill-conditioned: sub-pixel detection noise moves the camera by mm
    assert 0.3 < f.feature_px < 10 and 5e-4 < f.translation_m < 2e-2
    assert f.rotation_rad < math.radians(2)


@pytest.mark.render
def test_the_rule_sets_the_rendered_tolerances_and_the_json_reports_the_floor(rendered_plan):
    f, c = rendered_plan.noise_floor, rendered_plan.rule.criteria
    ideal = load_case("paper_unstable").criteria
    assert c.feature_tol_px == max(ideal.feature_tol_px, FLOOR_FACTOR * f.feature_px)
    assert c.translation_tol == max(ideal.translation_tol, FLOOR_FACTOR * f.translation_m)
    assert c.rotation_tol == max(ideal.rotation_tol, FLOOR_FACTOR * f.rotation_rad)
    assert c.noise_floor_px == f.feature_px
    assert c.twist_dead == ideal.twist_dead  # the stall threshold is the file's
    reported = rendered_plan.settings["noise_floor"]
    assert reported["feature_px"] == f.feature_px and reported["factor"] == FLOOR_FACTOR
    assert reported["translation_mm"] == pytest.approx(1e3 * f.translation_m)
    assert rendered_plan.settings["criteria"]["feature_tol_px"] == c.feature_tol_px


@pytest.mark.render
def test_the_measurement_is_deterministic(rendered_plan):
    """A fresh rig gives the same numbers as the plan's (memoized) measurement."""
    scn = load_case("paper_unstable")
    sensor = build_sensor(scn.camera.width, scn.camera.height, True, 0.0, None)
    again = measure_noise_floor(
        rendered_plan.make_rig, sensor, scn.law, scn.T_world_cam_star, rendered_plan.K_hat
    )
    assert again == rendered_plan.noise_floor


def test_ideal_features_have_no_floor_and_no_measurement(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("ideal features must not measure a floor")

    monkeypatch.setattr(plan_module, "measure_noise_floor", refuse)
    for name, opts in (
        ("paper_unstable", RunOptions(ideal_features=True)),
        ("free_paper_unstable", RunOptions()),
    ):
        scn = load_case(name)
        p = make_plan(scn, opts)
        assert p.noise_floor is None and p.settings["noise_floor"] is None
        c = p.rule.criteria
        assert c.noise_floor_px == 0.0
        assert c == dataclasses.replace(scn.criteria, max_iterations=p.steps)


def test_the_rule_raises_to_c_times_the_floor_and_never_lowers():
    ideal = OutcomeCriteria(feature_tol_px=0.05, translation_tol=5e-5, rotation_tol=1e-4)
    floor = NoiseFloor(feature_px=1.2, translation_m=2e-3, rotation_rad=3e-3)
    c = floored_criteria(ideal, floor)
    assert (c.feature_tol_px, c.translation_tol, c.rotation_tol) == pytest.approx(
        (FLOOR_FACTOR * 1.2, FLOOR_FACTOR * 2e-3, FLOOR_FACTOR * 3e-3)
    )
    assert c.noise_floor_px == 1.2 and c.twist_dead == ideal.twist_dead
    loose = OutcomeCriteria(feature_tol_px=50.0, translation_tol=1.0, rotation_tol=1.0)
    kept = floored_criteria(loose, floor)
    assert (kept.feature_tol_px, kept.translation_tol, kept.rotation_tol) == (50.0, 1.0, 1.0)
    assert floored_criteria(ideal, None) is ideal  # ideal features: unchanged, floor 0
    # a zero floor (a detection that never moves) keeps the file's tolerances
    zero = floored_criteria(ideal, NoiseFloor(0.0, 0.0, 0.0))
    assert zero.feature_tol_px == ideal.feature_tol_px and zero.noise_floor_px == 0.0


def test_a_rendered_rule_needs_its_measured_floor():
    with pytest.raises(ConfigurationError, match="noise_floor"):
        load_case("paper_unstable").rule(100, rendered=True)


def test_no_case_file_hand_sets_a_rendered_tolerance_and_the_key_is_refused():
    import tomllib

    for path in CASES_DIR.glob("*.toml"):
        assert "rendered_tolerance" not in path.read_text(), path.name
    data = tomllib.loads(case_path("paper_unstable").read_text())
    data["criteria"]["rendered_tolerance"] = {"feature_tol_px": 1.5}
    with pytest.raises(ConfigurationError) as err:
        scenario_from_dict(data, "x.toml")
    msg = str(err.value)
    assert "\n" not in msg and "criteria.rendered_tolerance" in msg and "noise_floor" in msg
