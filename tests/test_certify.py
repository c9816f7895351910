"""Certify-then-servo through the one runner: the paper's unstable 8 % case rescued on the Panda
(rendered features), the refusal, the on-line filter, and the command line."""

import dataclasses
import json

import numpy as np
import pytest

from controllers.errors import ConfigurationError
from controllers.estimation import ExplorationPlan
from controllers.exploration import plan_direction
from controllers.outcome import Outcome
from controllers.stability import closed_loop_eigenvalues
from scenarios.core.run_files import main
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import case_path, load_case, scenario_from_dict


@pytest.fixture(scope="module")
def rescued():
    return run(load_case("rescue_offline"), RunOptions())


def test_rescue_explores_certifies_and_converges_with_rendered_features(rescued):
    r, ex = rescued, rescued.exploration
    assert not r.guess.stable and r.guess.n_unstable == 1  # the constant guess: unstable
    assert ex.certified and r.outcome is Outcome.CONVERGED
    c = ex.final
    assert c.certificate.holds and c.certificate.worst_bound < c.certificate.margin
    assert c.baseline_m < load_case("rescue_offline").estimation.max_motion_m
    z_star = r.result.setup.z_star
    gamma = c.z_hat / z_star
    assert np.all(np.abs(gamma - 1) <= c.bounds)  # the bounds hold the true depths
    assert closed_loop_eigenvalues(r.result.setup.s_hat_star, z_star, c.z_hat)[0].real < 0
    assert r.prediction.stable  # the servo's prediction is at the certified ẑ*
    np.testing.assert_allclose(r.result.setup.z_hat_star, c.z_hat)
    assert 0.02 < c.sigma_px < 0.2  # the rendered detection noise, from the residuals
    # the checks before the last were refused: the bound shrinks with the baseline
    assert all(not k.certificate.holds for k in ex.checks[:-1])
    worst = [k.certificate.worst_bound for k in ex.checks]
    assert worst == sorted(worst, reverse=True)
    # there and back: 2k + 1 exploration periods before the servo
    assert ex.steps == 2 * ex.certified_view + 1
    est = r.summary["estimation"]
    assert est["certified"] and est["certified_view"] == ex.certified_view
    assert est["guess_prediction"]["stable"] is False and r.summary["prediction"]["stable"]


def test_constant_guess_twin_diverges_with_rendered_features(rescued):
    twin = load_case("paper_unstable")
    assert twin.estimation is None and twin.depth == load_case("rescue_offline").depth
    res = run(twin, RunOptions())
    assert not res.prediction.stable
    assert res.outcome is Outcome.DIVERGED
    assert res.exploration is None and res.summary["estimation"] is None


def test_refused_noise_level_ends_not_certified_without_servoing(tmp_path):
    r = run(load_case("rescue_refused"), RunOptions(out=tmp_path))
    ex = r.exploration
    assert r.outcome is Outcome.NOT_CERTIFIED and r.iterations == 0 and not ex.certified
    assert ex.final.certificate.worst_bound > ex.final.certificate.margin
    assert "not certified" in r.summary["reason"]
    summary = json.loads((tmp_path / "rescue_refused.json").read_text())
    assert summary["outcome"] == "not_certified" and summary["expected"] == "not_certified"
    assert summary["estimation"]["certified"] is False and summary["iterations"] == 0
    assert (tmp_path / "rescue_refused.rrd").is_file()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "rescue_refused.json",
        "rescue_refused.rrd",
    ]


def test_online_rescue_certifies_and_converges_ideal_features():
    scn = load_case("rescue_online")
    r = run(dataclasses.replace(scn, steps=100), RunOptions(ideal_features=True))
    assert not r.guess.stable
    assert r.exploration.certified and r.outcome is Outcome.CONVERGED
    assert r.exploration.final.certificate.holds


def test_planned_direction_keeps_the_points_in_view():
    p = np.array([[600.0, 240.0], [620.0, 100.0], [500.0, 400.0]])  # near the right border
    d, allowed = plan_direction(p, 0.9, 579.0, 640, 480, 0.05, 25.0)
    # camera +x moves the points left (away from the right border)
    assert d[0] == 1.0 and allowed == pytest.approx(0.05)
    p2 = np.array([[40.0, 30.0], [600.0, 450.0], [320.0, 240.0]])  # both corners: shortened
    _, allowed2 = plan_direction(p2, 0.9, 579.0, 640, 480, 0.05, 25.0)
    assert allowed2 < 0.05


def test_estimation_section_is_validated():
    import tomllib

    data = tomllib.loads(case_path("rescue_offline").read_text())
    scn = scenario_from_dict(data, "x.toml")
    assert scn.estimation == ExplorationPlan(max_motion_m=0.05, speed_m_s=0.05)
    bad = {**data, "estimation": {**data["estimation"], "max_motion_mm": -1.0}}
    with pytest.raises(ConfigurationError, match=r"x.toml: estimation.max_motion_mm = -1.0"):
        scenario_from_dict(bad, "x.toml")
    bad = {**data, "estimation": {**data["estimation"], "speed": 1.0}}
    with pytest.raises(ConfigurationError, match="unknown key"):
        scenario_from_dict(bad, "x.toml")


def test_the_front_door_runs_the_estimation_section(tmp_path, capsys):
    """scenarios/run.py on a rescue file certifies first (it used to servo on the guess and
    say nothing of the section)."""
    out = tmp_path / "o"
    argv = [str(case_path("rescue_offline")), "--ideal-features", "--no-record", "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "certify-then-servo" in printed and "certified at view" in printed
    summary = json.loads((out / "rescue_offline.json").read_text())
    assert summary["estimation"]["certified"] and summary["outcome"] == "converged"
