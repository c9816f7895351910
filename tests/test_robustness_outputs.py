"""Issue 12, runs and their outputs: real signals to a real subprocess, unusable --out, strict
JSON, stale and concurrent outputs, bad command-line values, a bad MUJOCO_GL. Every run here is
the free camera (or --ideal-features), bounded in time; each test stops what it started."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = [sys.executable, str(ROOT / "scenarios" / "run.py")]
STABLE = ROOT / "scenarios" / "cases" / "free_paper_stable.toml"
UNSTABLE = ROOT / "scenarios" / "cases" / "free_paper_unstable.toml"


def _strict(path: Path) -> dict:
    """The JSON, refusing NaN / Infinity (RFC 8259)."""

    def refuse(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _endless(tmp_path: Path, name: str = "endless") -> Path:
    """A free-camera run that converges and then keeps running (a huge dwell)."""
    text = STABLE.read_text().replace('name = "free_paper_stable"', f'name = "{name}"')
    text = text.replace("steps = 3000", "steps = 100000000").replace(
        "dwell = 10", "dwell = 1000000000"
    )
    p = tmp_path / f"{name}.toml"
    p.write_text(text)
    return p


def _verify_rrd(path: Path) -> None:
    rerun = Path(sys.executable).with_name("rerun")
    res = subprocess.run(
        [str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=60
    )
    assert res.returncode == 0, res.stderr[-500:]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def _no_stale(folder: Path, name: str) -> None:
    left = sorted(p.name for p in folder.iterdir() if p.name.startswith("."))
    assert left == [], left  # no lock, no partial file


# --- 1, 14: SIGTERM, SIGHUP and SIGINT end the run as interrupted, outputs complete ------------
def test_signals_end_runs_as_interrupted_with_complete_outputs(tmp_path):
    sigs = {"term": signal.SIGTERM, "hup": signal.SIGHUP, "int": signal.SIGINT}
    procs = {}
    for key in sigs:
        out = tmp_path / key
        out.mkdir()
        (out / "endless.rrd").write_bytes(b"an older recording")  # must be replaced, not mixed
        (out / "endless.json").write_text('{"outcome": "old"}')
        procs[key] = subprocess.Popen(
            [*RUN, str(_endless(tmp_path)), "--out", str(out), "--image-every", "5"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
        )
    try:
        deadline = time.time() + 60
        for key, proc in procs.items():  # wait until each run is past its set-up
            partial = tmp_path / key
            while not any(p.suffix == ".rrd" and "partial" in p.name for p in partial.iterdir()):
                assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
                time.sleep(0.1)
        time.sleep(1.0)
        for key, proc in procs.items():
            proc.send_signal(sigs[key])
        for key, proc in procs.items():
            _, err = proc.communicate(timeout=60)
            assert proc.returncode == 130, (key, err[-800:])
            assert "Traceback" not in err and "interrupted" in err
            out = tmp_path / key
            summary = _strict(out / "endless.json")
            assert summary["outcome"] == "interrupted" and summary["interrupted"] is True
            assert summary["iterations"] > 10
            _verify_rrd(out / "endless.rrd")
            _no_stale(out, "endless")
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


def test_a_second_run_into_the_same_out_is_refused_and_the_first_completes(tmp_path):
    out = tmp_path / "shared"
    first = subprocess.Popen(
        [*RUN, str(_endless(tmp_path)), "--out", str(out), "--no-record"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
    )
    try:
        deadline = time.time() + 60
        while not (out / ".endless.lock").exists():
            assert first.poll() is None and time.time() < deadline
            time.sleep(0.1)
        second = subprocess.run(
            [*RUN, str(_endless(tmp_path)), "--out", str(out), "--no-record"],
            capture_output=True,
            text=True,
            timeout=60,
            env=_env(),
        )
        assert second.returncode == 2 and "another run" in second.stderr
        assert str(first.pid) in second.stderr and len(second.stderr.strip().splitlines()) == 1
        first.send_signal(signal.SIGTERM)
        first.communicate(timeout=60)
        assert first.returncode == 130
        assert _strict(out / "endless.json")["outcome"] == "interrupted"
        _no_stale(out, "endless")
    finally:
        if first.poll() is None:
            os.kill(first.pid, signal.SIGKILL)
            first.wait(timeout=10)


# --- in-process runs: stale outputs, strict JSON, dead locks --------------------------------
def _main(argv):
    from scenarios.core import run_files as run_script

    return run_script.main([str(a) for a in argv])


def test_no_record_rerun_removes_a_stale_recording_and_json_is_strict(tmp_path):
    out = tmp_path / "o"
    assert _main([UNSTABLE, "--out", out, "--steps", "40"]) == 0
    assert (out / "free_paper_unstable.rrd").exists()
    assert _main([UNSTABLE, "--out", out, "--steps", "40", "--no-record"]) == 0
    assert not (out / "free_paper_unstable.rrd").exists()
    _strict(out / "free_paper_unstable.json")
    _no_stale(out, "free_paper_unstable")


def test_features_lost_and_zero_iteration_runs_write_strict_json(tmp_path):
    import dataclasses

    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    scn = load_case("free_paper_stable")
    far = dataclasses.replace(scn, initial_translation=(0.5, 0.0, 0.0), expected=None)
    res = run(far, RunOptions(out=tmp_path, record=False))
    assert res.outcome.value == "features_lost"
    summary = _strict(tmp_path / "free_paper_stable.json")
    assert summary["feature_error_px"]["final"] is None or isinstance(
        summary["feature_error_px"]["final"], float
    )
    assert summary["options"]["noise_px"] == 0.0


def test_a_lock_left_by_a_killed_run_is_taken_over(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=30)
    (out / ".free_paper_unstable.lock").write_text(str(dead.pid))
    assert _main([UNSTABLE, "--out", out, "--steps", "10", "--no-record"]) == 0
    _no_stale(out, "free_paper_unstable")


# --- 2, 3, 7, 8, 15, 17: bad values end with exit 2 and one line, before any work -----------
@pytest.mark.parametrize(
    "extra",
    [
        ["--out", ""],
        ["--out", "{file}"],
        ["--out", "{file}/sub"],
        ["--out", "{ro}"],
        ["--seed", "-1"],
        ["--steps", "0"],
        ["--steps", "2.5"],
        ["--image-every", "0"],
        ["--noise", "-1"],
        ["--noise", "nan"],
        ["--noise", "inf"],
        ["--noise", "1e308"],
        ["--gain", "nan"],
        ["--intrinsics", "1", "0", "1", "1"],
    ],
)
def test_bad_options_exit_2_with_one_line_and_touch_nothing(tmp_path, capsys, extra):
    a_file = tmp_path / "afile"
    a_file.write_text("x")
    ro = tmp_path / "ro"
    ro.mkdir()
    (ro / "free_paper_unstable.rrd").write_bytes(b"previous")
    ro.chmod(0o500)
    try:
        argv = [UNSTABLE, "--steps", "5"] + [
            e.format(file=a_file, ro=ro) if isinstance(e, str) else e for e in extra
        ]
        if os.geteuid() == 0 and "{ro}" in extra:
            pytest.skip("root can write into a read-only folder")
        with pytest.raises(SystemExit) as stop:
            _main(argv)
        code = stop.value.code
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1, err
        assert "Traceback" not in err
        assert (ro / "free_paper_unstable.rrd").read_bytes() == b"previous"
        assert not (Path.cwd() / "free_paper_unstable.json").exists()
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize(
    "script, argv",
    [
        ("experiment.py", ["gain", "--gains", "-1"]),
        ("paper_figure.py", ["fig1", "--step", "0"]),
        ("paper_figure.py", ["layout_search", "--samples", "0"]),
        ("paper_figure.py", ["fig3_4", "--mc", "0"]),
        ("paper_figure.py", ["intrinsics", "--eps", "-1"]),
        ("bench.py", ["loop", "--steps", "0"]),
        ("bench.py", ["sim", "--frames", "0"]),
        ("bench.py", ["analysis", "--loop-stride", "0"]),
        ("bench.py", ["kinematics", "--n", "0"]),
        ("bench.py", ["peer", "--steps", "0"]),
        ("bench.py", ["nosuch"]),
        ("experiment.py", []),
        ("show_scene.py", ["--out", "{file}"]),
        ("run_all.py", ["--out", "{file}"]),
        ("paper_figure.py", ["fig2", "--seed", "-1"]),
        ("run_all.py", ["--readme", "--steps", "3"]),
    ],
)
def test_helper_scripts_reject_bad_values_in_one_line(tmp_path, capsys, monkeypatch, script, argv):
    """The entry scripts themselves (scenarios/<script>, run as __main__, through their NAME
    dispatch): a bad value is one line on stderr and exit status 2."""
    import runpy

    a_file = tmp_path / "afile"
    a_file.write_text("x")
    path = ROOT / "scenarios" / script
    monkeypatch.setattr(sys, "argv", [str(path), *(a.format(file=a_file) for a in argv)])
    with pytest.raises(SystemExit) as stop:
        runpy.run_path(str(path), run_name="__main__")
    err = capsys.readouterr().err
    assert stop.value.code == 2 and len(err.strip().splitlines()) == 1, err


def test_run_all_takes_the_common_options(tmp_path, capsys):
    from scenarios.experiments import robot_table as run_all

    code = run_all.main(
        ["--steps", "3", "--seed", "1", "--ideal-features", "--no-record", "--out", str(tmp_path)]
    )
    assert code == 0
    for name in run_all.ROBOT_CASES:
        s = _strict(tmp_path / "ideal" / f"{name}.json")
        assert s["options"]["steps"] == 3 and s["options"]["seed"] == 1


def test_huge_noise_is_refused_by_the_library_too():
    from controllers.errors import ConfigurationError, InvalidInputError
    from controllers.sensors import IdealSensor, NoisySensor
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_case

    with pytest.raises(InvalidInputError, match="larger than any image"):
        NoisySensor(IdealSensor(), 1e308)
    with pytest.raises(ConfigurationError, match="larger than any image"):
        run(load_case("free_paper_stable"), RunOptions(noise_px=1e308))


# --- 6: a bad MUJOCO_GL: no crash at import, ideal runs work, rendering says why ---------------
@pytest.mark.parametrize("gl, said", [("bogus", "typo"), ("osmesa", "osmesa")])
def test_bad_mujoco_gl_blocks_only_rendering(tmp_path, gl, said):
    env = {**_env(), "MUJOCO_GL": gl}
    ok = subprocess.run(
        [*RUN, str(UNSTABLE), "--ideal-features", "--steps", "5", "--no-record", "--out", tmp_path],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert ok.returncode == 0, ok.stderr[-800:]
    robot = ROOT / "scenarios" / "cases" / "paper_unstable.toml"
    bad = subprocess.run(
        [*RUN, str(robot), "--steps", "2", "--no-record", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert bad.returncode == 2 and "Traceback" not in bad.stderr
    assert "RenderingUnavailableError" in bad.stderr and said in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "paper_unstable.json").exists()
