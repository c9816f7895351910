"""A study's data set opens everywhere: one Parquet table with pyarrow, Polars and DuckDB (in an
isolated environment the test starts), typed by the study's explicit schema, its columns
documented; its manifest ``_study.json`` (skipped by Parquet readers) and the refusal of the
older format (``study.json``)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from controllers.errors import ConfigurationError
from scenarios.core.scenario_file import case_path
from scenarios.study import report as study_report
from scenarios.study.dataset import (
    MANIFEST,
    OLD_MANIFEST,
    REJECTED,
    SCHEMA,
    part_path,
    read_dataset,
    read_manifest,
)
from scenarios.study.execute import execute
from scenarios.study.spec_file import load_study

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs" / "studies.md"

STUDY = f"""
name = "everywhere"
seed = 3
replicates = 3
chunk_size = 4
steps = 40
[base]
file = "{case_path("free_paper_stable").as_posix()}"
[factors]
depth_error = [0.0, 0.4]
interaction = ["desired", "mean"]
"""  # 12 runs in 3 chunks

#: run in an isolated environment: the folder as one table by each reader
READERS = r"""
import json, sys
import duckdb, polars, pyarrow.parquet as pq
d = sys.argv[1]
t = pq.read_table(d)
p = polars.read_parquet(d + "/*.parquet")
q = duckdb.sql(f"SELECT * FROM read_parquet('{d}/*.parquet')")
print(json.dumps({
    "pyarrow": [t.num_rows, t.column_names, sorted(t.column("run").to_pylist()),
                str(t.schema.field("pred_stable").type)],
    "polars": [p.height, p.columns, sorted(p["run"].to_list()), str(p.schema["pred_stable"])],
    "duckdb": [len(q.fetchall()), q.columns, sorted(r[0] for r in duckdb.sql(
        f"SELECT run FROM read_parquet('{d}/*.parquet')").fetchall()),
        dict(zip(q.columns, map(str, q.types)))["pred_stable"]],
}))
"""


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    folder = tmp_path_factory.mktemp("everywhere")
    spec_file = folder / "s.toml"
    spec_file.write_text(STUDY)
    out = folder / "data"
    execute(load_study(spec_file), out, workers=0, progress=False)
    study_report.main([str(out)])  # its report goes into the folder too: _report/
    return spec_file, out


def test_the_folder_holds_parts_and_underscored_names_only(study):
    _, out = study
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted([MANIFEST, "_report", *(part_path(out, k).name for k in range(3))])
    m = read_manifest(out)
    assert m["format"] == 3 and m["study_file"]["text"] == STUDY
    assert (out / "_report" / "summary.md").is_file()


def test_the_parts_carry_the_explicit_schema(study):
    _, out = study
    for k in range(3):
        assert pq.read_schema(part_path(out, k)).remove_metadata().equals(SCHEMA)
    t = pq.read_table(out)  # the folder as one table, the manifest and _report/ skipped
    assert t.schema.remove_metadata().equals(SCHEMA)
    assert t.num_rows == 12 and t.sort_by("run").equals(read_dataset(out))
    for name in ("run", "iterations", "outcome_iteration", "decide_steps", "cap"):
        assert SCHEMA.field(name).type == pa.int64()
    assert SCHEMA.field("pred_stable").type == pa.bool_()
    assert SCHEMA.field("outcome").type == pa.string()


def test_every_column_is_documented():
    text = DOCS.read_text()
    documented = set(re.findall(r"^\| `([a-z_0-9]+)` \|", text, re.M))
    assert set(SCHEMA.names) <= documented, set(SCHEMA.names) - documented


def test_pyarrow_polars_and_duckdb_read_one_table(study, tmp_path):
    _, out = study
    uv = shutil.which("uv")
    if uv is None:
        pytest.skip("no uv on PATH: the isolated environment cannot be created")
    script = tmp_path / "readers.py"
    script.write_text(READERS)
    cmd = [uv, "run", "--isolated", "--no-project", "--with", "pyarrow", "--with", "polars",
           "--with", "duckdb", "python", str(script), str(out)]  # fmt: skip
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.skip("the isolated environment (pyarrow, polars, duckdb) took over 300 s")
    if p.returncode != 0 and "Traceback" not in p.stderr:  # uv failed, not the script
        last = (p.stderr.strip().splitlines() or ["no message"])[-1]
        pytest.skip(f"the isolated environment cannot be created: {last}")
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    want = [12, list(SCHEMA.names), list(range(12))]
    assert got["pyarrow"][:3] == want
    assert got["polars"][:3] == want
    assert got["duckdb"][:3] == want
    assert [got[k][3] for k in ("pyarrow", "polars", "duckdb")] == ["bool", "Boolean", "BOOLEAN"]


def test_the_older_format_is_refused_in_one_line(study, tmp_path, capsys):
    spec_file, out = study
    old = tmp_path / "old"
    shutil.copytree(out, old)
    (old / MANIFEST).rename(old / OLD_MANIFEST)
    with pytest.raises(ConfigurationError, match="older format") as exc:
        read_manifest(old)
    assert "\n" not in str(exc.value)
    with pytest.raises(ConfigurationError, match="older format"):
        execute(load_study(spec_file), old, workers=0, resume=True, progress=False)
    with pytest.raises(SystemExit) as stop:
        study_report.main([str(old), "--out", str(tmp_path / "r")])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert "older format" in err and len(err.strip().splitlines()) == 1


def test_resume_moves_a_refused_part_into_an_underscored_folder(study, tmp_path):
    spec_file, out = study
    again = tmp_path / "again"
    shutil.copytree(out, again)
    shutil.copy(part_path(again, 0), part_path(again, 1))  # chunk 1 holds chunk 0's runs
    res = execute(load_study(spec_file), again, workers=0, resume=True, progress=False)
    assert (res.computed, res.skipped) == (1, 2)
    assert [p.name for p in (again / REJECTED).iterdir()] == [part_path(again, 1).name]
    assert pq.read_table(again).num_rows == 12  # the refused part is not read
