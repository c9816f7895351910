"""The eye-in-hand closed loop: outcomes asserted against the analysis' prediction.

Most runs use ideal features (exact projection, no rendering) — the claims are about the
control loop and the robot, not the camera; one run has rendering + OpenCV in the loop.
"""

import dataclasses
import json

import numpy as np
import pytest

from controllers.outcome import Outcome, observed_stable
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import case_path, load_case
from scenarios.recording import entity_paths

PAPER_STABLE = str(case_path("paper_stable"))


def ideal(tmp_path, **kw):
    return RunOptions(out=tmp_path, ideal_features=True, record=False, quiet=True, **kw)


@pytest.fixture(scope="module")
def unstable_run(tmp_path_factory):
    return run(load_case("paper_unstable"), ideal(tmp_path_factory.mktemp("unstable")))


def test_paper_stable_case_converges_as_predicted(tmp_path):
    res = run(load_case("paper_stable"), ideal(tmp_path))
    assert res.prediction.stable and res.prediction.sufficient.holds
    assert res.outcome is Outcome.CONVERGED
    fe = res.trace.feature_error_px
    # decided at its horizon (reached + N + dwell) or once the error reached the 1e-9 px floor
    st = res.result.state
    assert len(fe) == res.outcome_iteration + 1 and st.observed_rate < 0
    assert st.horizon == len(fe) or fe[-1] < 1e-9
    assert fe[-1] < 1e-3 < fe[0]
    assert res.summary["prediction_agrees"] is True
    assert res.summary["final_translation_error_mm"] < 1e-3


def test_paper_unstable_case_diverges_after_a_slow_start(unstable_run):
    res = unstable_run
    assert not res.prediction.stable and res.prediction.n_unstable == 1
    assert not res.prediction.sufficient.holds
    assert res.outcome is Outcome.DIVERGED  # with this gain and start (see the gain study)
    assert observed_stable(res.outcome) is False and res.summary["prediction_agrees"] is True
    fe = res.trace.feature_error_px
    t = np.linalg.norm(res.trace.translation_error, axis=1)
    # at iteration 100 it still looks converged (the stable modes have died out)...
    assert fe[100] < 1e-3 * fe[0] and t[100] < 0.5 * t[0]
    # ...then the unstable mode takes over
    assert fe[-1] > 500 * fe[100]
    assert t[-1] > 0.1
    assert res.summary["departure_iteration"] > 300


def test_noise_makes_the_unstable_case_leave_sooner(unstable_run, tmp_path):
    noisy = run(load_case("paper_unstable_noise"), ideal(tmp_path, seed=3))
    assert not noisy.prediction.stable
    assert observed_stable(noisy.outcome) is False
    assert noisy.summary["departure_iteration"] < unstable_run.summary["departure_iteration"]


def test_intrinsics_error_case_matches_its_prediction(tmp_path):
    res = run(load_case("paper_stable_intrinsics"), ideal(tmp_path))
    assert not res.prediction.intrinsics_known and res.prediction.sufficient is None
    assert observed_stable(res.outcome) == res.prediction.stable


@pytest.mark.parametrize("name", ["planar_green", "planar_red"])
def test_planar_normal_cases_match_the_map(name, tmp_path):
    scenario = load_case(name)
    res = run(scenario, ideal(tmp_path))
    assert res.prediction.stable == (scenario.name == "planar_green")
    assert observed_stable(res.outcome) == res.prediction.stable
    assert res.summary["prediction_agrees"] is True


@pytest.mark.parametrize("name", ["demo_exact_desired", "demo_constant_current"])
def test_ibvs_demo_converges_from_a_large_displacement(name, tmp_path):
    scn = load_case(name)
    res = run(scn, ideal(tmp_path))
    assert res.outcome is Outcome.CONVERGED
    assert res.trace.feature_error_px[0] > 100.0
    assert res.summary["final_translation_error_mm"] < 0.5


def test_deterministic_under_a_seed(tmp_path):
    scn = dataclasses.replace(load_case("paper_unstable_noise"), steps=120)
    a = run(scn, ideal(tmp_path, seed=5))
    b = run(scn, ideal(tmp_path, seed=5))
    c = run(scn, ideal(tmp_path, seed=6))
    np.testing.assert_array_equal(a.trace.twist, b.trace.twist)
    assert not np.array_equal(a.trace.twist, c.trace.twist)


@pytest.mark.render
def test_rendered_features_in_the_loop_and_recording(tmp_path):
    """Render + OpenCV in the loop; the .rrd reads back with Rerun's reader; JSON summary."""
    scn = dataclasses.replace(load_case("paper_stable"), steps=150)
    res = run(scn, RunOptions(out=tmp_path, ideal_features=False, record=True, quiet=True))
    # converged to the noise floor of detection (see rendered_tolerance), and bounded
    assert res.outcome is Outcome.CONVERGED
    assert np.all(res.trace.feature_error_px[60:] < 1.5)
    assert np.all(np.linalg.norm(res.trace.translation_error[60:], axis=1) < 3e-3)
    paths = entity_paths(res.rrd_path)
    for expected in (
        "/world/camera",
        "/world/camera/image",
        "/world/camera/image/rgb",
        "/world/camera/image/current",
        "/world/camera/image/desired",
        "/world/camera/image/trails",
        "/world/target_points",
        "/world/target/plate",
        "/world/robot/panda_link3",
        "/plots/feature_error/norm",
        "/plots/feature_error/points",
        "/plots/twist",
        "/plots/joint_velocity",
        "/plots/pose_error/translation",
        "/plots/pose_error/rotation",
        "/plots/prediction",
        "/summary",
    ):
        assert expected in paths, (expected, sorted(paths))
    summary = json.loads(res.json_path.read_text())
    assert summary["outcome"] == "converged" and summary["prediction"]["stable"] is True
    # JPEG images every 2nd step: a 600-step run stays a few MB (meshes ~1 MB once)
    assert res.rrd_path.stat().st_size < 1.5e6 + 9e3 * len(res.trace.feature_error_px)


@pytest.mark.render
def test_rendered_demo_converges_to_half_a_pixel(tmp_path):
    scn = load_case("demo_exact_desired")
    res = run(scn, RunOptions(out=tmp_path, ideal_features=False, record=False, quiet=True))
    assert res.outcome is Outcome.CONVERGED
    assert res.trace.feature_error_px[-1] < 0.5 and res.trace.feature_error_px[0] > 100


def test_interrupted_run_still_writes_its_files(tmp_path, monkeypatch):
    import sim.world

    calls = {"n": 0}
    real_step = sim.world.World.step

    def step(self, *a, **kw):
        calls["n"] += 1
        if calls["n"] == 30:
            raise KeyboardInterrupt
        return real_step(self, *a, **kw)

    monkeypatch.setattr(sim.world.World, "step", step)
    scn = dataclasses.replace(load_case("paper_unstable"), steps=200)
    with pytest.raises(KeyboardInterrupt):
        run(scn, RunOptions(out=tmp_path, ideal_features=True, record=True, quiet=True))
    summary = json.loads((tmp_path / "paper_unstable.json").read_text())
    assert summary["interrupted"] is True and summary["iterations"] == 30
    assert "/plots/twist" in entity_paths(tmp_path / "paper_unstable.rrd")


def test_unknown_options_are_rejected(tmp_path):
    from controllers.errors import ConfigurationError

    with pytest.raises(ConfigurationError):
        run(load_case("paper_stable"), ideal(tmp_path, steps=0))
    with pytest.raises(SystemExit):
        from scenarios.core.run_files import main

        main([PAPER_STABLE, "--bogus"])


@pytest.mark.parametrize("ideal_features", [True, False], ids=["ideal", "rendered"])
def test_target_out_of_view_ends_with_features_lost(tmp_path, ideal_features):
    """A start pose that does not see the whole target ends at once with a named outcome,
    its summary written — never a wrong correspondence or a traceback."""
    scn = dataclasses.replace(
        load_case("paper_stable"), initial_translation=(0.35, 0.0, 0.0), steps=50
    )
    res = run(
        scn, RunOptions(out=tmp_path, ideal_features=ideal_features, record=False, quiet=True)
    )
    assert res.outcome is Outcome.FEATURES_LOST and res.outcome_iteration == 0
    assert json.loads(res.json_path.read_text())["outcome"] == "features_lost"


def test_command_line_what_if_overrides(tmp_path):
    from scenarios.core.run_files import main

    argv = [
        PAPER_STABLE,
        "--ideal-features",
        "--no-record",
        "--steps",
        "60",
        "--out",
        str(tmp_path),
    ]
    assert main([*argv, "--constant-depth", "0.95", "--gain", "5"]) == 0
    s = json.loads((tmp_path / "paper_stable.json").read_text())
    assert s["options"]["depth"] == "constant 0.95 m" and s["z_hat_star"] == [0.95] * 6
    assert s["options"]["gain"] == "ConstantGain(lam=5.0)" and s["expected"] is None
    assert main([*argv, "--intrinsics", "1.1", "1.1", "1", "1"]) == 0
    s = json.loads((tmp_path / "paper_stable.json").read_text())
    assert s["prediction"]["intrinsics_known"] is False
    for bad in (
        ["--constant-depth", "1", "--depth-scale", "2"],
        ["--constant-depth", "-1"],
        ["--interaction", "median"],
    ):
        with pytest.raises(SystemExit) as exc:
            main([*argv, *bad])
        assert exc.value.code == 2


@pytest.mark.render
def test_rendered_teaching_is_noise_free_even_with_image_noise():
    """s* is taught once, carefully: with σ = 1 px on the measurements, the taught desired
    points are the clean detection (the old runner taught them noisy: up to 1.24 px off the
    exact projection) and the prediction is computed from them."""
    scn = dataclasses.replace(load_case("paper_unstable_noise"), steps=5)
    assert scn.noise_px == 1.0
    res = run(scn, RunOptions(ideal_features=False))
    setup = res.result.setup
    err = np.linalg.norm(setup.p_star - setup.p_star_exact, axis=1)
    assert err.max() < 0.3, err
    clean = run(dataclasses.replace(scn, noise_px=0.0), RunOptions(ideal_features=False))
    np.testing.assert_array_equal(setup.p_star, clean.result.setup.p_star)
    # the measurements themselves are noisy: ~σ·√2 per point away from the clean ones
    d = res.trace.pixels[0] - clean.trace.pixels[0]
    assert 0.3 < float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) < 3.0
