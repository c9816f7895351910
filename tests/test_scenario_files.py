"""Scenario files (scenarios/cases/*.toml): every file loads; the planar files' assumed normals
sit in their regions of the map; the free-camera twins carry the reproduction's settings; bad
files give one clear line (exit 2 from the command line); the README's example file is the
committed one and it runs. (When the robot cases moved from Python factories to these files,
each file was checked field by field against its factory — commit 856aca3 — and the factories
were then removed: the files are the one source.)"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controllers.errors import ConfigurationError
from controllers.ibvs import ConstantGain, TwistLimit
from controllers.lie import invert
from controllers.outcome import Outcome
from controllers.stability import q11_matrix
from scenarios.core.readme_blocks import README
from scenarios.core.scenario_file import (
    CASES_DIR,
    case_path,
    load_case,
    load_scenario,
    show_toml_value,
)
from scenarios.paper import common as paper_common

REPO = Path(__file__).resolve().parent.parent
ROBOT_CASES = {
    "paper_unstable",
    "paper_stable",
    "paper_unstable_noise",
    "paper_stable_intrinsics",
    "planar_green",
    "planar_red",
    "demo_exact_desired",
    "demo_exact_current",
    "demo_exact_mean",
    "demo_constant_desired",
    "demo_constant_current",
    "demo_constant_mean",
}


def at_goal(scn):
    """(s*, z*) of the scenario's target at its desired pose."""
    X = scn.target.points_in(invert(scn.T_world_cam_star) @ scn.T_world_target)
    return X[:, :2] / X[:, 2:], X[:, 2]


def assert_same_target(a, b):
    assert (a.name, a.style, a.texture_px) == (b.name, b.style, b.texture_px)
    assert np.allclose(a.plate_size, b.plate_size)
    assert np.allclose(a.points, b.points) and np.allclose(a.radii, b.radii)
    assert (a.T_target_cam_reference is None) == (b.T_target_cam_reference is None)
    if a.T_target_cam_reference is not None:
        assert np.allclose(a.T_target_cam_reference, b.T_target_cam_reference)


def test_every_file_loads_and_is_named_after_its_stem():
    files = sorted(CASES_DIR.glob("*.toml"))
    assert {p.stem for p in files} >= ROBOT_CASES | {"free_paper_stable", "example"}
    for path in files:
        assert load_scenario(path).name == path.stem


@pytest.mark.parametrize("case", ["stable", "unstable"])
def test_free_camera_twins_have_the_reproduction_settings_and_outcomes(case, tmp_path):
    """The free-camera twins hold the paper's settings (λ = 5 s⁻¹, Δt = 0.04 s, no saturation,
    the §IV-C start, 3000 steps, a camera 0.5 m off has diverged) on the robot twin's target
    and depths, and end as they say."""
    from scenarios.core.runner import RunOptions, run

    scn = load_case(f"free_paper_{case}")
    robot = load_case(f"paper_{case}")
    assert (scn.world, scn.features, scn.steps) == ("free_camera", "ideal", 3000)
    assert scn.control_period == 0.04 and scn.gain == ConstantGain(5.0)
    assert scn.limit == TwistLimit(math.inf, math.inf)
    assert scn.criteria.max_translation == 0.5 and not scn.hold_convergence
    assert np.allclose(scn.initial_translation, [-1e-3] * 3)
    assert np.allclose(np.degrees(scn.initial_rotation), [0.48, 0.96, 1.44])
    assert_same_target(scn.target, robot.target)
    assert scn.depth == robot.depth
    res = run(scn, RunOptions(out=tmp_path, record=False, quiet=True))
    assert res.outcome is scn.expected


def test_paper_settings_are_read_from_the_case_files(tmp_path, monkeypatch):
    """scenarios.paper.common types none of the paper's settings: change them in (a copy of)
    the case files and the reproduction's scenario, settings and batch settings change."""
    import scenarios.core.scenario_file as scenario_file

    for name in ("free_paper_stable", "free_paper_unstable", "paper_unstable_noise"):
        (tmp_path / f"{name}.toml").write_text(case_path(name).read_text())
    path = tmp_path / "free_paper_stable.toml"
    text = path.read_text()
    for old, new in (
        ("gain = 5.0", "gain = 7.0"),
        ("control_period_s = 0.04", "control_period_s = 0.03"),
        ("steps = 3000", "steps = 1234"),
        ("translation_mm = [-1.0, -1.0, -1.0]", "translation_mm = [2.0, -1.0, -1.0]"),
        ("max_translation_m = 0.5", "max_translation_m = 0.4"),
    ):
        assert old in text
        text = text.replace(old, new)
    path.write_text(text)
    noise = tmp_path / "paper_unstable_noise.toml"
    noise.write_text(noise.read_text().replace("noise_px = 1.0", "noise_px = 2.5"))
    monkeypatch.setattr(scenario_file, "CASES_DIR", tmp_path)
    scn = paper_common.free_paper("stable")
    s = paper_common.settings(scn)
    assert (s["lambda"], s["dt"], s["criteria"]["max_iterations"]) == (7.0, 0.03, 1234)
    assert np.allclose(s["t0_m"], [2e-3, -1e-3, -1e-3])
    assert s["criteria"]["max_translation"] == 0.4
    b = paper_common.batch_settings(scn)
    assert (b["lam"], b["dt"], b["criteria"].max_iterations) == (7.0, 0.03, 1234)
    assert np.allclose(paper_common.batch_problem(scn)[2][:3, 3], [2e-3, -1e-3, -1e-3])
    assert paper_common.fig4_noise_px() == 2.5
    assert paper_common.settings(paper_common.free_paper("unstable"))["lambda"] == 5.0


@pytest.mark.parametrize("name, stable", [("planar_green", True), ("planar_red", False)])
def test_planar_files_assumed_normal_is_in_its_region_of_the_map(name, stable):
    """Recompute the stability map at the file's n̂ (max Re eig Q11 for the file's own target
    and pose, section IV-A): green must be stable, red unstable."""
    scn = load_case(name)
    s, z = at_goal(scn)
    z_hat = scn.depth.assumed_depths(s, z)
    max_real = float(np.linalg.eigvals(q11_matrix(s, z, z_hat)).real.max())
    assert (max_real < 0) == stable, max_real
    assert abs(max_real) > 1e-3  # not on the boundary: a clear case


# --- bad files ---------------------------------------------------------------------------------
VALID = """name = "bad"
world = "panda"
[target]
kind = "paper"
case = "stable"
[depth]
model = "paper"
[law]
interaction = "desired"
gain = 10.0
"""

BAD = {
    "unknown_key": (VALID + "gian = 3\n", "law.gian: unknown key; expected one of: interaction"),
    "unknown_section": (VALID + "[lawz]\ngain = 3\n", "lawz: unknown section"),
    "wrong_type": (VALID.replace('world = "panda"', 'steps = "many"'), 'steps = "many": expected'),
    "negative_gain": (
        VALID.replace("gain = 10.0", "gain = -1"),
        "law.gain = -1: expected a number > 0 or a table {lambda_0, lambda_inf, slope}",
    ),
    "bad_interaction": (
        VALID.replace('"desired"', '"median"'),
        'law.interaction = "median": expected one of "desired", "current", "mean"',
    ),
    "bad_world": (VALID.replace('"panda"', '"mars"'), 'world = "mars": expected one of "panda"'),
    "missing_key": (VALID.replace('model = "paper"', ""), "depth.model: missing; expected one of"),
    "toml_syntax": (VALID + "steps = \n", "TOML syntax error"),
    "adaptive_gain": (
        VALID.replace("gain = 10.0", "gain = { lambda_0 = 1.0, lambda_inf = 2.0, slope = 3 }"),
        "law.gain.lambda_0 = 1.0: expected a number ≥ lambda_inf",
    ),
    "explicit_length": (
        VALID.replace('model = "paper"', 'model = "explicit"\nvalues_m = [0.9, 0.9]'),
        "depth.values_m = [0.9, 0.9]: expected a list of 6 numbers > 0",
    ),
    "paper_depth_without_paper_target": (
        VALID.replace('kind = "paper"\ncase = "stable"', 'kind = "planar_dots"\ndistance_m = 0.6'),
        'depth.model = "paper": expected a [target] of kind "paper"',
    ),
    "free_camera_rendered": (
        VALID.replace('world = "panda"', 'world = "free_camera"\nfeatures = "rendered"'),
        'features = "rendered": expected "ideal"',
    ),
    "criteria_units": (
        VALID + "[criteria]\nrotation_tol_deg = 0\n",
        "criteria.rotation_tol_deg = 0",
    ),
}


def test_values_in_the_messages_are_written_as_the_file_would():
    assert show_toml_value('say "hi"\\') == '"say \\"hi\\"\\\\"'
    assert [show_toml_value(v) for v in (math.inf, -math.inf, math.nan)] == ["inf", "-inf", "nan"]
    assert [show_toml_value(v) for v in (True, 3, 0.5, "é")] == ["true", "3", "0.5", '"é"']
    assert show_toml_value({"a": [1, 2.0], "b": {"c": False}}) == "{a = [1, 2.0], b = {c = false}}"


def write_bad(tmp_path, key) -> Path:
    path = tmp_path / f"{key}.toml"
    path.write_text(BAD[key][0])
    return path


@pytest.mark.parametrize("key", sorted(BAD))
def test_bad_file_names_the_key_the_value_and_what_was_expected(key, tmp_path):
    path = write_bad(tmp_path, key)
    with pytest.raises(ConfigurationError) as exc:
        load_scenario(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    assert BAD[key][1] in msg, msg


def test_valid_base_of_the_bad_files_loads(tmp_path):
    path = tmp_path / "good.toml"
    path.write_text(VALID)
    assert load_scenario(path).name == "bad"


def test_command_line_rejects_each_bad_file_with_one_line_and_exit_2(tmp_path):
    """scenarios/run.py in a subprocess: exit 2, one line on stderr, nothing run (parallel)."""
    procs = {
        key: subprocess.Popen(
            [
                sys.executable,
                "scenarios/run.py",
                str(write_bad(tmp_path, key)),
                "--no-record",
                "--out",
                str(tmp_path / "out"),
            ],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for key in sorted(BAD)
    }
    for key, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 2, (key, out, err)
        lines = err.strip().splitlines()
        assert len(lines) == 1 and BAD[key][1] in lines[0], (key, err)
        assert out == ""
    assert not (tmp_path / "out").exists()


def test_command_line_checks_every_file_before_running_any(tmp_path, capsys):
    from scenarios.core.run_files import main

    good = str(case_path("example"))
    out = tmp_path / "out"
    argv = ["--ideal-features", "--no-record", "--out", str(out)]
    assert main([good, str(write_bad(tmp_path, "bad_world")), *argv]) == 2
    assert main([good, good, *argv]) == 2  # two files, one name: outputs would collide
    assert main([good, "--only", "nope", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "mars" in err[0] and "example" in err[1] and "nope" in err[2]
    assert not out.exists()


# --- the documented example ------------------------------------------------------------------
FORMAT_PAGE = REPO / "docs" / "scenario-files.md"


def documented_example() -> str:
    text = FORMAT_PAGE.read_text()
    return re.search(r"```toml\n(.*?)```", text, flags=re.DOTALL).group(1)


def test_documented_example_is_the_committed_file():
    assert documented_example() == case_path("example").read_text()
    assert "uv run scenarios/run.py scenarios/cases/example.toml" in FORMAT_PAGE.read_text()
    assert "docs/scenario-files.md" in README.read_text()  # the README links to the format


def test_readme_example_runs_to_its_expected_outcome(tmp_path):
    from scenarios.core.run_files import main

    scn = load_case("example")
    assert scn.expected is Outcome.CONVERGED
    argv = [str(case_path("example")), "--ideal-features", "--no-record", "--steps", "250"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "example.json").read_text())
    assert summary["outcome"] == scn.expected.value and summary["prediction_agrees"] is True
