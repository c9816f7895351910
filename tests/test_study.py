"""Studies (scenarios/study/): spec validation, seeds, rows = single runs (outcome and the
prediction of controllers.stability), resume without duplicates, interruption, the report's
numbers."""

from __future__ import annotations

import math
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from controllers.depth import PerturbedDepth
from controllers.errors import ConfigurationError
from controllers.ibvs import ConstantGain, InteractionChoice
from controllers.lie import so3_log
from scenarios.core.runner import RunOptions, run
from scenarios.core.scenario_file import case_path
from scenarios.study.chunk import run_chunk
from scenarios.study.dataset import TIMING_COLUMNS, part_path, read_dataset
from scenarios.study.execute import execute
from scenarios.study.problem import base_points, problem
from scenarios.study.report import report
from scenarios.study.spec_file import load_study
from scenarios.study.stats import confusion, load, wilson

ROOT = Path(__file__).resolve().parent.parent
FREE_BASE = case_path("free_paper_stable")

SMALL = f"""
name = "small"
seed = 7
replicates = 6
chunk_size = 16
steps = 300
[base]
file = "{FREE_BASE.as_posix()}"
[factors]
depth_error = [0.0, 0.25, 0.5]
interaction = ["desired", "current", "mean"]
roll_deg = {{ uniform = [0.0, 60.0] }}
noise_px = 0.2
"""


def write(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def without_timing(table):
    return table.drop_columns(list(TIMING_COLUMNS))


# --- the spec ----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("change", "key"),
    [
        (("depth_error = [0.0, 0.25, 0.5]", "depth_error = [0.0, 1.5]"), "factors.depth_error"),
        (("interaction = [", "interactoin = ["), "factors.interactoin"),
        (("replicates = 6", "replicates = 0"), "replicates"),
        (("noise_px = 0.2", "noise_px = -1"), "factors.noise_px"),
        (("roll_deg = { uniform = [0.0, 60.0] }", "roll_deg = { uniform = [60.0, 0.0] }"),
         "factors.roll_deg.uniform"),
        (('[base]\nfile = "', '[base]\nfile = "nowhere/'), "base"),
    ],
)  # fmt: skip
def test_bad_spec_names_the_key(tmp_path, change, key):
    text = SMALL.replace(*change)
    assert text != SMALL
    with pytest.raises(ConfigurationError) as exc:
        load_study(write(tmp_path, text))
    msg = str(exc.value)
    assert key in msg and "\n" not in msg


def test_cli_rejects_a_bad_spec_before_anything_runs(tmp_path):
    spec = write(tmp_path, SMALL.replace("gain", "gain").replace("steps = 300", "steps = 0"))
    out = tmp_path / "out"
    p = subprocess.run(
        [sys.executable, str(ROOT / "scenarios/study.py"), str(spec), "--out", str(out)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert p.returncode == 2
    assert len(p.stderr.strip().splitlines()) == 1 and "steps = 0" in p.stderr
    assert not out.exists()


def test_free_camera_base_must_fit_the_batch(tmp_path):
    text = SMALL.replace(FREE_BASE.as_posix(), case_path("paper_stable").as_posix())
    text = text.replace("[factors]", '[factors]\nworld = "free_camera"')
    with pytest.raises(ConfigurationError, match="twist saturation"):
        load_study(write(tmp_path, text))


def test_run_seeds_are_seedsequence_children_and_grid_order(tmp_path):
    spec = load_study(write(tmp_path, SMALL))
    assert spec.total_runs == 3 * 3 * 6 and spec.grid_names == ("depth_error", "interaction")
    kids = np.random.SeedSequence(7).spawn(spec.total_runs)
    want = [int(k.generate_state(1, np.uint64)[0] >> np.uint64(1)) for k in kids]
    assert spec.seeds(0, spec.total_runs).tolist() == want
    cols = spec.runs(10, 30)  # any slice gives the same values as the whole
    whole = spec.runs(0, spec.total_runs)
    for key in cols:
        assert np.array_equal(cols[key], whole[key][10:30])
    assert whole["interaction"][:6].tolist() == ["desired"] * 6
    assert whole["interaction"][6:12].tolist() == ["current"] * 6
    assert set(whole["depth_error"][18:36]) == {0.25}
    assert np.all((whole["roll_deg"] >= 0) & (whole["roll_deg"] <= 60))
    assert len(set(whole["roll_deg"].tolist())) == spec.total_runs


# --- rows are the engine's runs ----------------------------------------------------------------
def test_free_camera_rows_equal_single_runs_of_the_engine(tmp_path):
    spec = load_study(write(tmp_path, SMALL))
    rows = run_chunk(spec, 0, 0, spec.total_runs).to_pylist()
    cols = spec.runs(0, spec.total_runs)
    Xb = base_points(spec)
    checked = set()
    for i in range(0, spec.total_runs, 5):
        r = {k: cols[k][i] for k in cols}
        p = problem(spec, r, Xb)
        scn = replace(
            spec.scenario_for("free_camera"),
            depth=PerturbedDepth(tuple(p.gamma - 1)),
            choice=InteractionChoice.parse(str(r["interaction"])),
            gain=ConstantGain(float(r["gain"])),
            initial_translation=tuple(p.T0[:3, 3]),
            initial_rotation=tuple(so3_log(p.T0[:3, :3])),
            noise_px=float(r["noise_px"]),
            expected=None,
        )
        single = run(scn, RunOptions(seed=int(r["seed"]), record=False)).result
        row = rows[i]
        assert row["outcome"] == single.outcome.value, i
        assert row["outcome_iteration"] == single.outcome_iteration
        fe = single.trace.feature_error_px
        assert row["final_feature_error_px"] == pytest.approx(fe[-1], rel=1e-6, abs=1e-9)
        assert row["min_feature_error_px"] == pytest.approx(fe.min(), rel=1e-6, abs=1e-9)
        retreat = 1e3 * np.max(-single.trace.translation_error[:, 2])
        assert row["max_retreat_mm"] == pytest.approx(retreat, rel=1e-6)
        pr = single.prediction
        assert row["pred_max_real"] == pytest.approx(pr.max_real, abs=1e-9)
        assert row["pred_routh_hurwitz"] == pr.routh_hurwitz
        assert row["pred_margin"] == pytest.approx(pr.sufficient.margin, rel=1e-9, abs=1e-12)
        checked.add((r["interaction"], float(r["depth_error"]), single.outcome.value))
    assert len({c[0] for c in checked}) == 3 and len({c[2] for c in checked}) >= 2


def test_depth_models_planar_scale_and_random_layouts(tmp_path):
    text = SMALL.replace("depth_error = [0.0, 0.25, 0.5]", "depth_error = [0.0, 20.0]")
    text = text.replace("[factors]", '[factors]\ndepth_model = ["planar", "scale"]\n'
                        "layout_points = [0, 8]")  # fmt: skip
    spec = load_study(write(tmp_path, text))
    rows = run_chunk(spec, 0, 0, spec.total_runs).to_pylist()
    scale = [r for r in rows if r["depth_model"] == "scale" and r["layout_points"] == 0]
    # a constant depth factor never changes the local verdict (§III-A.2): Q = −I·(1/c) …
    assert all(r["pred_stable"] and r["pred_margin"] == pytest.approx(0, abs=1e-12) for r in scale)
    assert {r["n_points"] for r in rows} == {6, 8}
    planar = [r for r in rows if r["depth_model"] == "planar" and r["depth_error"] == 20.0]
    assert len({round(r["pred_max_real"], 9) for r in planar}) > 1  # a random tilt axis per run
    assert all(r["outcome"] in {o for o in (
        "converged", "diverged", "local_minimum", "features_lost", "iteration_cap")}
        for r in rows)  # fmt: skip


def test_panda_rows_come_from_the_runner_and_agree_with_the_free_camera(tmp_path):
    text = SMALL.replace(FREE_BASE.as_posix(), case_path("paper_stable").as_posix())
    text = text.replace("steps = 300", "steps = 40").replace("replicates = 6", "replicates = 1")
    text = text.replace("noise_px = 0.2", 'world = "panda_ideal"\ngain = 10.0')
    text = text.replace('interaction = ["desired", "current", "mean"]', 'interaction = "mean"')
    spec = load_study(write(tmp_path, text))
    assert spec.total_runs == 3
    rows = run_chunk(spec, 0, 0, 3).to_pylist()
    assert [r["world"] for r in rows] == ["panda_ideal"] * 3
    assert all(r["iterations"] >= 1 and r["outcome"] for r in rows)
    # the prediction at s* is the analysis of the same γ on the Panda's own s*, z*
    assert rows[0]["pred_max_real"] == pytest.approx(-1.0, abs=1e-6)  # ρ = 0: Q = −I
    assert rows[2]["pred_max_real"] > rows[0]["pred_max_real"]


# --- resume, interruption ----------------------------------------------------------------------
def test_resume_computes_only_missing_chunks_and_never_duplicates(tmp_path):
    spec = load_study(write(tmp_path, SMALL))
    a, b = tmp_path / "a", tmp_path / "b"
    r1 = execute(spec, a, workers=0, progress=False)
    assert r1.computed == len(spec.chunks()) == 4
    full = without_timing(read_dataset(a))
    assert full.num_rows == spec.total_runs
    assert sorted(full.column("run").to_pylist()) == list(range(spec.total_runs))
    part_path(a, 2).unlink()
    with pytest.raises(ConfigurationError, match="--resume"):
        execute(spec, a, workers=0, progress=False)
    r2 = execute(spec, a, workers=0, resume=True, progress=False)
    assert (r2.computed, r2.skipped) == (1, 3)
    assert without_timing(read_dataset(a)).equals(full)
    r3 = execute(spec, a, workers=0, resume=True, progress=False)
    assert r3.computed == 0
    other = load_study(write(tmp_path, SMALL.replace("seed = 7", "seed = 8"), "o.toml"))
    with pytest.raises(ConfigurationError, match=r"another hash .*the study's values"):
        execute(other, a, workers=0, resume=True, progress=False)
    execute(spec, b, workers=0, progress=False)
    assert without_timing(read_dataset(b)).equals(full)  # deterministic


def test_sigint_stops_with_whole_parts_and_resume_finishes(tmp_path):
    text = SMALL.replace("replicates = 6", "replicates = 12").replace(
        "chunk_size = 16", "chunk_size = 12"
    )
    text = text.replace("steps = 300", "steps = 800")
    spec_path = write(tmp_path, text)
    out = tmp_path / "out"
    cmd = [sys.executable, str(ROOT / "scenarios/study.py"), str(spec_path), "--out", str(out),
           "--workers", "0"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list(out.glob("part-*.parquet")) and time.monotonic() < deadline:
            time.sleep(0.01)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    spec = load_study(spec_path)
    n_parts = len(list(out.glob("part-*.parquet")))
    assert proc.returncode == 130 and "--resume" in err, err
    assert 1 <= n_parts < len(spec.chunks())
    assert not list(out.glob(".*.tmp"))
    res = execute(spec, out, workers=0, resume=True, progress=False)
    assert res.computed == len(spec.chunks()) - n_parts
    table = read_dataset(out)
    assert sorted(table.column("run").to_pylist()) == list(range(spec.total_runs))


# --- the report --------------------------------------------------------------------------------
def test_wilson_interval_known_values():
    lo, hi = wilson(5, 10)
    assert (float(lo), float(hi)) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson(0, 10)
    assert float(lo) == pytest.approx(0.0, abs=1e-12) and float(hi) == pytest.approx(0.2775, 1e-3)
    assert math.isnan(float(wilson(0, 0)[0]))


def test_report_counts_match_the_data(tmp_path):
    spec = load_study(write(tmp_path, SMALL.replace("roll_deg = { uniform = [0.0, 60.0] }", "")))
    execute(spec, tmp_path / "d", workers=0, progress=False)
    d, pngs = report(tmp_path / "d")
    assert [p.name for p in pngs] == ["convergence.png", "rates.png"]
    assert all(p.stat().st_size > 10_000 for p in pngs)
    table = read_dataset(tmp_path / "d").to_pylist()
    c = confusion(d, "desired")
    want = {}
    for r in table:
        if r["interaction"] == "desired":
            key = ("stable" if r["pred_stable"] else "unstable", r["outcome"])
            want[key] = want.get(key, 0) + 1
    assert c == want and sum(c.values()) == 18
    text = (tmp_path / "d" / "_report" / "summary.md").read_text()
    k = sum(1 for r in table if r["interaction"] == "mean" and r["depth_error"] == 0.25
            and r["outcome"] == "converged")  # fmt: skip
    lo, hi = wilson(k, 6)
    assert (
        f"{100 * k / 6:.1f} % [{max(0.0, 100 * float(lo)):.1f}, {min(100.0, 100 * float(hi)):.1f}]"
        in text
    )
    assert load(tmp_path / "d").n == spec.total_runs
