"""Studies refuse what they cannot vouch for: foreign, duplicated, out-of-range or corrupt parts
and manifests (recomputed by --resume, refused by the report in one line); a changed base
scenario or code on --resume; sizes and factor levels that could only fail late; bad --out,
--scheduler and --security values; a signal while the LocalCluster starts; TLS to a scheduler
on 127.0.0.1. Every process a test starts is stopped by that test (by pid)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from controllers.errors import ConfigurationError
from scenarios.core.scenario_file import case_path
from scenarios.study import cli as study_cli
from scenarios.study import identity
from scenarios.study import report as study_report
from scenarios.study.dataset import MANIFEST, REJECTED, TIMING_COLUMNS, part_path, read_dataset
from scenarios.study.execute import execute
from scenarios.study.report import REPORT
from scenarios.study.spec_file import MAX_CHUNKS, MAX_RUNS, load_study

ROOT = Path(__file__).resolve().parent.parent
STUDIES = sorted((ROOT / "scenarios" / "studies").glob("*.toml"))

TINY = """
name = "tiny"
seed = {seed}
replicates = 4
chunk_size = 4
steps = 30
[base]
file = "base.toml"
[factors]
depth_error = [0.0, 0.3]
interaction = "mean"
"""  # 8 free-camera runs in 2 chunks


def tiny(tmp_path: Path, seed: int = 1, name: str = "s.toml") -> Path:
    """A tiny study whose base scenario is a copy in tmp_path (so that a test can change it)."""
    base = tmp_path / "base.toml"
    if not base.exists():
        shutil.copy(case_path("free_paper_stable"), base)
    p = tmp_path / name
    p.write_text(TINY.format(seed=seed))
    return p


def rows(out: Path):
    return read_dataset(out).drop_columns(list(TIMING_COLUMNS))


def one_line_exit_2(capsys, call) -> str:
    """``call()`` ends with exit status 2 and one line on stderr (returned)."""
    try:
        code = call()
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


@pytest.fixture
def done(tmp_path):
    """A finished tiny study: (its file, its folder, its rows)."""
    spec = tiny(tmp_path)
    out = tmp_path / "out"
    execute(load_study(spec), out, workers=0, progress=False)
    return spec, out, rows(out)


# --- 1. the study hash covers what a row depends on ---------------------------------------------
def test_a_changed_base_scenario_is_refused_on_resume(tmp_path, done, capsys):
    spec, out, _ = done
    part_path(out, 1).unlink()
    base = tmp_path / "base.toml"
    base.write_text(base.read_text().replace("gain = 5.0", "gain = 6.0"))
    err = one_line_exit_2(
        capsys, lambda: study_cli.main([str(spec), "--out", str(out), "--workers", "0", "--resume"])
    )
    assert "base scenario" in err and "--out" in err
    assert not part_path(out, 1).exists()  # nothing of the new base was written
    # the study file's bytes are the same: the refusal comes from the resolved base
    with pytest.raises(ConfigurationError, match="base scenario"):
        execute(load_study(spec), out, workers=0, resume=True, progress=False)


def test_the_hash_covers_the_code_version(tmp_path, done, monkeypatch):
    spec, out, _ = done
    m = json.loads((out / MANIFEST).read_text())
    assert set(m["hash_parts"]) == {"spec", "base", "code"}
    assert m["code_version"]["package"] and m["code_version"]["source"]
    monkeypatch.setattr(identity, "code_version", lambda: {"package": "9.9", "source": "x"})
    with pytest.raises(ConfigurationError, match="code"):
        execute(load_study(spec), out, workers=0, resume=True, progress=False)


def test_a_part_from_another_study_is_not_counted(tmp_path, done, capsys):
    spec, out, ref = done
    other = tiny(tmp_path, seed=2, name="o.toml")
    execute(load_study(other), tmp_path / "other", workers=0, progress=False)
    shutil.copy(part_path(tmp_path / "other", 1), part_path(out, 1))  # same name, same runs
    err = one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
    assert "part-000001.parquet" in err and "another study" in err
    res = execute(load_study(spec), out, workers=0, resume=True, progress=False)
    assert (res.computed, res.skipped) == (1, 1)
    assert rows(out).equals(ref)
    assert [p.name for p in (out / REJECTED).iterdir()] == ["part-000001.parquet"]


def test_duplicated_and_out_of_range_parts_are_refused(tmp_path, done, capsys):
    spec, out, ref = done
    shutil.copy(part_path(out, 0), out / "part-0.parquet")  # runs 0-3 twice
    err = one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
    assert "part-0.parquet" in err
    (out / "part-0.parquet").unlink()
    shutil.copy(part_path(out, 0), part_path(out, 1))  # chunk 1 holds chunk 0's runs
    shutil.copy(part_path(out, 0), part_path(out, 7))  # the study has 2 chunks
    err = one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
    assert "part-000001.parquet" in err or "part-000007.parquet" in err
    with pytest.raises(ConfigurationError, match="part-000007"):
        read_dataset(out)
    res = execute(load_study(spec), out, workers=0, resume=True, progress=False)
    assert res.computed == 1 and not part_path(out, 7).exists()
    assert rows(out).equals(ref)
    assert sorted(p.name for p in (out / REJECTED).iterdir()) == [
        "part-000001.parquet", "part-000007.parquet"]  # fmt: skip


def test_a_part_with_corrupt_pages_is_recomputed_and_refused_by_the_report(done, capsys):
    spec, out, ref = done
    path = part_path(out, 1)
    size, footer = path.stat().st_size, pq.read_metadata(path).serialized_size
    data = bytearray(path.read_bytes())
    mid = (size - 8 - footer) // 2
    data[mid : mid + 48] = b"\xa5" * 48  # the pages, not the footer
    path.write_bytes(bytes(data))
    pq.read_metadata(path)  # the footer still reads: a footer check would count it as done
    err = one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
    assert "part-000001.parquet" in err and "--resume" in err
    res = execute(load_study(spec), out, workers=0, resume=True, progress=False)
    assert (res.computed, res.skipped) == (1, 1)
    assert rows(out).equals(ref)


@pytest.mark.parametrize(
    "text", ["{not json", "[1, 2]", '{"name": "tiny"}', '{"name": "x", "study_hash": 3}']
)
def test_a_corrupt_or_foreign_manifest_is_one_line(done, capsys, text):
    spec, out, _ = done
    (out / MANIFEST).write_text(text)
    one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
    one_line_exit_2(
        capsys, lambda: study_cli.main([str(spec), "--out", str(out), "--workers", "0", "--resume"])
    )


# --- 2. sizes and levels that could only fail late are refused at load --------------------------
def test_too_many_chunks_are_refused_at_load(tmp_path):
    text = TINY.format(seed=1).replace("replicates = 4", f"replicates = {MAX_RUNS}")
    text = text.replace("chunk_size = 4", "chunk_size = 1").replace("[0.0, 0.3]", "0.0")
    tiny(tmp_path)
    (tmp_path / "s.toml").write_text(text)
    t0 = time.perf_counter()
    with pytest.raises(ConfigurationError) as exc:
        load_study(tmp_path / "s.toml")
    msg = str(exc.value)
    assert "chunk_size = 1" in msg and str(MAX_CHUNKS) in msg and "\n" not in msg
    assert time.perf_counter() - t0 < 5


@pytest.mark.parametrize(
    ("factor", "key"),
    [
        ("intrinsics_error = 1e300", "factors.intrinsics_error"),
        ("intrinsics_error = -0.999999999", "factors.intrinsics_error"),
        ("layout_points = 64", "factors.layout_points"),
        ('depth_model = "scale"\ndepth_error = 1e300', "factors.depth_error"),
        ("noise_px = 1e300", "factors.noise_px"),
        ("noise_px = 20000.0", "factors.noise_px"),
        ("rotation_deg = [1e300, 0, 1]", "factors.rotation_deg"),
        ("roll_deg = 1e300", "factors.roll_deg"),
    ],
)
def test_levels_that_cannot_run_are_refused_at_load(tmp_path, capsys, factor, key):
    spec = tiny(tmp_path)
    spec.write_text(spec.read_text().replace("depth_error = [0.0, 0.3]", factor))
    with pytest.raises(ConfigurationError) as exc:
        load_study(spec)
    assert key in str(exc.value) and "\n" not in str(exc.value)
    out = tmp_path / "out"
    one_line_exit_2(
        capsys, lambda: study_cli.main([str(spec), "--out", str(out), "--workers", "0"])
    )
    assert not out.exists()  # refused before its manifest


def test_an_extreme_base_start_is_one_line(tmp_path):
    spec = tiny(tmp_path)
    base = tmp_path / "base.toml"
    base.write_text(base.read_text().replace("[0.48, 0.96, 1.44]", "[1e300, 0, 0]"))
    with pytest.raises(ConfigurationError) as exc:
        load_study(spec)
    assert "base" in str(exc.value) and "\n" not in str(exc.value)


def test_the_repository_studies_still_load():
    for path in STUDIES:
        assert load_study(path).total_runs > 0


# --- 3. --out, --scheduler, the report's folder -------------------------------------------------
def test_empty_out_is_refused(tmp_path, capsys, monkeypatch, done):
    _, out, _ = done
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    spec = tiny(tmp_path)
    one_line_exit_2(capsys, lambda: study_cli.main([str(spec), "--out", "", "--workers", "0"]))
    one_line_exit_2(capsys, lambda: study_report.main([str(out), "--out", ""]))
    one_line_exit_2(capsys, lambda: study_report.main([str(out), str(out), "--out", " "]))
    assert list(cwd.iterdir()) == []


@pytest.mark.parametrize(
    "address",
    ["garbage", "tcp://", "tcp://127.0.0.1", "tcp://127.0.0.1:0", "tcp://127.0.0.1:99999",
     "http://127.0.0.1:8786", "127.0.0.1:8786", "tcp://a b:8786", "tls://127.0.0.1:8786"],
)  # fmt: skip
def test_a_bad_scheduler_address_is_one_line(tmp_path, capsys, address):
    spec = tiny(tmp_path)
    out = tmp_path / "out"
    err = one_line_exit_2(
        capsys, lambda: study_cli.main([str(spec), "--out", str(out), "--scheduler", address])
    )
    assert "--scheduler" in err or "--security" in err
    assert not out.exists()


def test_report_of_a_read_only_data_set_is_one_line_or_goes_to_out(tmp_path, done, capsys,
                                                                    monkeypatch):  # fmt: skip
    _, out, _ = done
    real_access = os.access

    def access(path, mode, *a, **k):  # root ignores the mode bits: say what they would say
        if mode & os.W_OK and Path(path).resolve().is_relative_to(out.resolve()):
            return False
        return real_access(path, mode, *a, **k)

    monkeypatch.setattr(os, "access", access)
    out.chmod(0o555)
    try:
        err = one_line_exit_2(capsys, lambda: study_report.main([str(out)]))
        assert "--out" in err and not (out / REPORT).exists()
        rep = tmp_path / "rep"
        assert study_report.main([str(out), "--out", str(rep)]) == 0
        assert (rep / "summary.md").is_file() and (rep / "convergence.png").is_file()
    finally:
        out.chmod(0o755)


# --- 4. secure when asked: --security and TLS ---------------------------------------------------
def make_certs(folder: Path) -> Path:
    """A CA and one certificate signed by it (for 127.0.0.1), with openssl; the security file."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]

    def ssl(*args):
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True, timeout=30)

    ssl("req", "-x509", *ec, "-keyout", "ca-key.pem", "-out", "ca.pem", "-days", "1", "-subj",
        "/CN=study-test-ca")  # fmt: skip
    ssl("req", *ec, "-keyout", "key.pem", "-out", "req.csr", "-subj", "/CN=127.0.0.1")
    (folder / "ext.cnf").write_text("subjectAltName = IP:127.0.0.1\n")
    ssl("x509", "-req", "-in", "req.csr", "-CA", "ca.pem", "-CAkey", "ca-key.pem",
        "-CAcreateserial", "-out", "cert.pem", "-days", "1", "-extfile", "ext.cnf")  # fmt: skip
    sec = folder / "security.toml"
    sec.write_text('ca_file = "ca.pem"\ncert = "cert.pem"\nkey = "key.pem"\n')
    return sec


needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="no openssl CLI")


@needs_openssl
def test_a_bad_security_file_is_one_line(tmp_path, capsys):
    spec = tiny(tmp_path)
    certs = tmp_path / "certs"
    certs.mkdir()
    good = make_certs(certs)
    sec = study_cli.security_from_file(good)
    assert sec.require_encryption and sec.tls_ca_file == str(certs / "ca.pem")
    assert sec.tls_client_cert == str(certs / "cert.pem")
    assert sec.tls_client_key == str(certs / "key.pem")
    bad = {
        "missing.toml": None,
        "syntax.toml": "ca_file = ",
        "unknown.toml": 'ca_file = "ca.pem"\ncert = "cert.pem"\npassword = "x"\n',
        "nocert.toml": 'ca_file = "ca.pem"\n',
        "nofile.toml": 'ca_file = "nowhere.pem"\ncert = "cert.pem"\n',
        "notpem.toml": 'ca_file = "ca.pem"\ncert = "security.toml"\n',
        "wrongkey.toml": 'ca_file = "ca.pem"\ncert = "cert.pem"\nkey = "ca-key.pem"\n',
    }
    out = tmp_path / "out"
    for name, text in bad.items():
        if text is not None:
            (certs / name).write_text(text)
        argv = [str(spec), "--out", str(out), "--scheduler", "tls://127.0.0.1:8786",
                "--security", str(certs / name)]  # fmt: skip
        err = one_line_exit_2(capsys, lambda argv=argv: study_cli.main(argv))
        assert "--security" in err and name in err, err
    argv = [str(spec), "--out", str(out), "--scheduler", "tcp://127.0.0.1:8786", "--security",
            str(good)]  # fmt: skip
    assert "tls://" in one_line_exit_2(capsys, lambda: study_cli.main(argv))
    assert not out.exists()


@needs_openssl
def test_a_study_runs_on_a_tls_scheduler_on_loopback(tmp_path, done):
    from distributed import LocalCluster

    _, _, ref = done
    spec = tiny(tmp_path)
    certs = tmp_path / "certs"
    certs.mkdir()
    sec_file = make_certs(certs)
    sec = study_cli.security_from_file(sec_file)
    from distributed.security import Security

    server = Security(tls_ca_file=sec.tls_ca_file, tls_scheduler_cert=sec.tls_client_cert,
                      tls_scheduler_key=sec.tls_client_key, tls_worker_cert=sec.tls_client_cert,
                      tls_worker_key=sec.tls_client_key, tls_client_cert=sec.tls_client_cert,
                      tls_client_key=sec.tls_client_key, require_encryption=True)  # fmt: skip
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, host="127.0.0.1",
                           protocol="tls://", security=server, dashboard_address=None)  # fmt: skip
    with cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        cmd = [sys.executable, str(ROOT / "scenarios/study.py"), str(spec), "--out",
               str(tmp_path / "tls")]  # fmt: skip
        p = subprocess.run([*cmd, "--scheduler", address, "--security", str(sec_file)],
                           capture_output=True, text=True, timeout=120)  # fmt: skip
        assert p.returncode == 0, p.stderr
        assert rows(tmp_path / "tls").equals(ref)


# --- a signal while the LocalCluster starts -----------------------------------------------------
def test_sigterm_while_the_local_cluster_starts_ends_cleanly(tmp_path):
    import psutil

    spec = tiny(tmp_path)
    cmd = [sys.executable, str(ROOT / "scenarios/study.py"), str(spec), "--out",
           str(tmp_path / "out"), "--workers", "1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, psutil.Process] = {}
    try:
        me = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        while not seen and time.monotonic() < deadline and proc.poll() is None:
            for c in me.children(recursive=True):
                seen.setdefault(c.pid, c)
            time.sleep(0.005)
        assert seen, "the LocalCluster started no process"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    try:
        assert proc.returncode == 130, err
        assert "Traceback" not in err and "interrupted" in err, err
        _, alive = psutil.wait_procs(list(seen.values()), timeout=15)
        assert not alive, f"left running: {alive}"
    finally:
        for c in seen.values():
            if c.is_running():
                c.kill()
