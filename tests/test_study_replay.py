"""From a row to its run: ``scenarios/run.py --from-study DIR --run N`` rebuilds run N of a
study and runs it through the one runner (the generic loop, also for a free-camera row that the
study ran through the batch), with its recording and JSON summary, and compares it with the
row; a tampered row is reported as different (exit 1), bad input is one line (exit 2) before
any work."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pytest

from scenarios.core import run_files
from scenarios.core.scenario_file import case_path
from scenarios.study.dataset import MANIFEST, OLD_MANIFEST, part_path, read_dataset, write_part
from scenarios.study.execute import execute
from scenarios.study.replay import replay_command
from scenarios.study.spec_file import load_study

FREE = """
name = "free"
seed = 11
replicates = 4
chunk_size = 8
steps = 300
[base]
file = "base.toml"
[factors]
depth_error = [0.0, 0.5]
interaction = ["desired", "mean"]
noise_px = 0.2
"""  # 16 free-camera runs in 2 chunks

PANDA = f"""
name = "panda"
seed = 5
replicates = 1
steps = 40
[base]
file = "{case_path("paper_stable").as_posix()}"
[factors]
world = "panda_ideal"
depth_error = [0.0, 0.5]
interaction = "mean"
gain = 10.0
"""


def study(folder: Path, text: str, base: str | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if base is not None:
        shutil.copy(case_path(base), folder / "base.toml")
    (folder / "s.toml").write_text(text)
    out = folder / "data"
    execute(load_study(folder / "s.toml"), out, workers=0, progress=False)
    return out


@pytest.fixture(scope="module")
def free(tmp_path_factory):
    return study(tmp_path_factory.mktemp("free"), FREE, "free_paper_stable")


def replay(capsys, *args) -> tuple[int, str, str]:
    try:
        code = run_files.main(["--from-study", *map(str, args)])
    except SystemExit as exc:
        code = exc.code
    got = capsys.readouterr()
    return code, got.out, got.err


def test_a_free_camera_row_replays_through_the_generic_loop(free, tmp_path, capsys):
    table = read_dataset(free)
    outcomes = table.column("outcome").to_pylist()
    picks = sorted({outcomes.index(o) for o in set(outcomes)})  # one run of each outcome
    assert len(picks) >= 2, outcomes
    for n in picks:
        code, out, err = replay(capsys, free, "--run", n, "--out", tmp_path)
        assert code == 0, err
        assert f"run {n} of free ({free}): the replay agrees with its row" in out
        summary = json.loads((tmp_path / f"free-run{n}.json").read_text())
        assert (tmp_path / f"free-run{n}.rrd").stat().st_size > 1000
        assert json.dumps(summary).count(outcomes[n]) >= 1
    assert replay_command(free, 3) == f"uv run scenarios/run.py --from-study {free} --run 3"


def test_a_panda_ideal_row_replays_exactly(tmp_path, capsys):
    data = study(tmp_path / "p", PANDA)
    row = read_dataset(data).to_pylist()[1]
    code, out, err = replay(capsys, data, "--run", 1, "--out", tmp_path / "o")
    assert code == 0, err
    assert "the replay agrees with its row" in out
    assert f"{row['outcome']} at iteration {row['outcome_iteration']}" in out
    assert (tmp_path / "o" / "panda-run1.rrd").is_file()


def test_a_tampered_row_is_reported_as_different(free, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(free, data)
    m = json.loads((data / MANIFEST).read_text())
    table = read_dataset(data).slice(8, 8)  # chunk 1: runs 8–15
    it = table.column("outcome_iteration")
    fe = table.column("final_feature_error_px")
    table = table.set_column(
        table.schema.get_field_index("outcome_iteration"),
        "outcome_iteration",
        pc.add(it, pa.scalar(1, pa.int64())),
    )
    table = table.set_column(table.schema.get_field_index("final_feature_error_px"),
                             "final_feature_error_px", pc.multiply(fe, 1.01))  # fmt: skip
    write_part(data, 1, table, m["study_hash"], 8, 16)
    code, _, err = replay(capsys, data, "--run", 9, "--out", tmp_path / "o", "--no-record")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "the replay differs from its row" in lines[0]
    row_it = it.to_pylist()[1]
    assert f"outcome_iteration: row {row_it + 1}, replay {row_it}" in lines[0]
    assert "final_feature_error_px: row " in lines[0]
    assert "iterations:" not in lines[0] and "outcome:" not in lines[0]
    code, _, err = replay(capsys, data, "--run", 1, "--out", tmp_path / "o", "--no-record")
    assert code == 0, err  # chunk 0 is untouched


def test_bad_input_is_one_line_before_any_work(free, tmp_path, capsys):
    old = tmp_path / "old"
    shutil.copytree(free, old)
    (old / MANIFEST).rename(old / OLD_MANIFEST)
    missing = tmp_path / "missing"
    shutil.copytree(free, missing)
    part_path(missing, 1).unlink()
    out = tmp_path / "o"
    for args, why in [
        ((tmp_path / "nowhere", "--run", 0), "no such folder"),
        ((free, "--run", 16), "has runs 0–15"),
        ((tmp_path, "--run", 0), f"no {MANIFEST}"),
        ((old, "--run", 0), "older format"),
        ((missing, "--run", 9), "part-000001.parquet is missing"),
        ((free,), "--from-study DIR and --run N go together"),
        ((free, "--run", 0, "--steps", "5"), "--steps"),
        ((free, "--run", 0, "--gain", "2"), "--gain"),
        ((free, "--run", 0, str(case_path("paper_stable"))), "no scenario file"),
    ]:
        code, stdout, err = replay(capsys, *args, "--out", out)
        assert code == 2, (args, err)
        assert len(err.strip().splitlines()) == 1 and why in err, (args, err)
        assert "Traceback" not in err and stdout == ""
    assert not out.exists() or not list(out.iterdir())


def test_a_changed_base_scenario_is_refused(tmp_path, capsys):
    folder = tmp_path / "s"
    data = study(folder, FREE.replace("replicates = 4", "replicates = 1"), "free_paper_stable")
    base = folder / "base.toml"
    base.write_text(base.read_text().replace("gain = 5.0", "gain = 6.0"))
    code, _, err = replay(capsys, data, "--run", 0, "--out", tmp_path / "o")
    assert code == 2 and "has changed since" in err and "base scenario" in err
