"""Certify-then-servo: the paper's unstable 8 % case rescued on the Panda (rendered features)."""

import dataclasses

import numpy as np
import pytest

from controllers.errors import ConfigurationError
from controllers.estimation import ExplorationPlan
from controllers.outcome import Outcome
from controllers.stability import closed_loop_eigenvalues
from scenarios.core.certify import main, plan_direction, run_certified
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import case_path, load_case, scenario_from_dict


@pytest.fixture(scope="module")
def rescued():
    return run_certified(load_case("rescue_offline"), RunOptions())


def test_rescue_explores_certifies_and_converges_with_rendered_features(rescued):
    r = rescued
    assert not r.guess.stable and r.guess.n_unstable == 1  # the constant guess: unstable
    assert r.certified and r.outcome is Outcome.CONVERGED
    c = r.final
    assert c.certificate.holds and c.certificate.worst_bound < c.certificate.margin
    assert c.baseline_m < load_case("rescue_offline").estimation.max_motion_m
    gamma = c.z_hat / r.z_star
    assert np.all(np.abs(gamma - 1) <= c.bounds)  # the bounds hold the true depths
    assert closed_loop_eigenvalues(r.result.setup.s_hat_star, r.z_star, c.z_hat)[0].real < 0
    assert r.result.prediction.stable
    assert 0.02 < r.final.sigma_px < 0.2  # the rendered detection noise, from the residuals
    # the checks before the last were refused: the bound shrinks with the baseline
    assert all(not k.certificate.holds for k in r.checks[:-1])
    worst = [k.certificate.worst_bound for k in r.checks]
    assert worst == sorted(worst, reverse=True)


def test_constant_guess_twin_diverges_with_rendered_features(rescued):
    twin = load_case("paper_unstable")
    assert twin.estimation is None and twin.depth == load_case("rescue_offline").depth
    res = run(twin, RunOptions())
    assert not res.prediction.stable
    assert res.outcome is Outcome.DIVERGED


def test_refused_noise_level_ends_not_certified_without_servoing(tmp_path):
    r = run_certified(load_case("rescue_refused"), RunOptions(out=tmp_path))
    assert r.outcome is Outcome.NOT_CERTIFIED and r.result is None and not r.certified
    assert r.final.certificate.worst_bound > r.final.certificate.margin
    assert "not certified" in r.reason
    assert (tmp_path / "rescue_refused.certify.json").is_file()
    from scenarios.recording import entity_paths

    paths = entity_paths(tmp_path / "rescue_refused.certify.rrd")
    assert "/estimation/certificate/margin" in paths and "/estimation/events" in paths
    assert "/estimation/depth/0/bound_low" in paths


def test_online_rescue_certifies_and_converges_ideal_features():
    scn = load_case("rescue_online")
    r = run_certified(dataclasses.replace(scn, steps=100), RunOptions(ideal_features=True))
    assert not r.guess.stable
    assert r.certified and r.outcome is Outcome.CONVERGED
    assert r.final.certificate.holds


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


def test_cli_refuses_a_file_without_estimation(capsys):
    assert main([str(case_path("paper_unstable")), "--no-record"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no [estimation] section" in err[0]
