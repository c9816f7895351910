"""The recording's sinks under a hostile audit: a --connect with no viewer, a full disk, signals
while the recorder waits, --serve on loopback only, and bad --save / --url before any work.
Every wait is bounded (each subprocess has a timeout); every process a test starts is stopped
by its pid at the end; servers bind to 127.0.0.1 only."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUN = [sys.executable, str(ROOT / "scenarios" / "run.py")]
CASES = ROOT / "scenarios" / "cases"
PANDA = CASES / "paper_stable.toml"
FREE = CASES / "free_paper_stable.toml"
RERUN = Path(sys.executable).with_name("rerun")
#: a recorder's close may take this long at most (its documented sink timeout is 5 s)
BOUND_S = 15.0


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


def _dead_url() -> str:
    """A gRPC URL on 127.0.0.1 where nothing listens (a port just freed)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    return f"rerun+http://127.0.0.1:{port}/proxy"


class _Lines:
    """The lines a pipe has given so far (read by a daemon thread: no read ever blocks)."""

    def __init__(self, pipe) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe) -> None:
        for line in pipe:
            self.lines.append(line)

    def text(self, timeout: float = 30) -> str:
        self._thread.join(timeout)
        return "".join(self.lines)

    def wait_for(self, word: str, proc: subprocess.Popen, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while not any(word in line for line in self.lines):
            assert proc.poll() is None, f"ended before {word!r}: {self.text(1)[-2000:]}"
            assert time.monotonic() < deadline, f"no {word!r} within {timeout} s"
            time.sleep(0.05)


def _start(argv, **kw) -> tuple[subprocess.Popen, _Lines, _Lines]:
    proc = subprocess.Popen(
        [str(a) for a in argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        cwd=ROOT,
        **kw,
    )
    return proc, _Lines(proc.stdout), _Lines(proc.stderr)


def _stop(proc: subprocess.Popen) -> None:
    """SIGKILL by pid if still alive (a test never leaves a process behind)."""
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def _kill_pids(pids) -> None:
    for pid in pids:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie (exited, not yet reaped by its parent) is not running
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _verify_rrd(path: Path) -> None:
    res = subprocess.run(
        [str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-800:]


# --- the recorder alone, in a subprocess (a hang is a timeout, not a stuck test run) -----------
RECORDER = """
import signal, sys, time
import numpy as np
from controllers import errors
RecordingError = getattr(errors, "RecordingError", errors.IBVSError)  # before it existed
from scenarios.recording import Recorder, RecorderSetup, RerunSinks, StepLog

S = np.array([[100.0, 100.0], [200.0, 100.0], [200.0, 150.0], [100.0, 150.0]])
SETUP = RecorderSetup(
    K=np.array([[400.0, 0, 159.5], [0, 400.0, 119.5], [0, 0, 1]]), width=320, height=240,
    s_star_pixels=S, target_points_world=np.c_[S / 1000, np.ones(4)],
    T_world_cam_star=np.eye(4), world="free_camera",
)

def step(k, image=None):
    return StepLog(k, 0.04 * k, S, np.ones(4, bool), np.ones(4), np.zeros(6), np.zeros(0),
                   np.zeros(3), np.zeros(3), np.eye(4), image=image)

def record(path, sinks, steps=20, images=False, alarm=None):
    rng = np.random.default_rng(0)
    rec = Recorder(path, SETUP, sinks=sinks, image_every=1)
    for k in range(steps):
        img = rng.integers(0, 255, (240, 320, 3), dtype=np.uint8) if images else None
        rec.log_step(step(k, img))
    t0 = time.monotonic()
    if alarm is not None:
        def interrupt(signum, frame):
            raise KeyboardInterrupt("alarm")
        signal.signal(signal.SIGALRM, interrupt)
        signal.setitimer(signal.ITIMER_REAL, alarm)
    try:
        rec.close()
        print("CLOSED", flush=True)
    except RecordingError as exc:
        print("RAISED", exc, flush=True)
    except KeyboardInterrupt:
        print("INTERRUPTED", flush=True)
    print(f"WAITED {time.monotonic() - t0:.2f}", flush=True)
"""


def _recorder_script(body: str, timeout: float = 60, preexec=None) -> tuple[str, str]:
    """Run ``body`` after :data:`RECORDER` in a subprocess (bounded): its stdout and stderr;
    it must exit with status 0 (no abort at exit)."""
    proc, out, err = _start([sys.executable, "-c", RECORDER + body], preexec_fn=preexec)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        _stop(proc)
        pytest.fail(f"the recorder did not end within {timeout} s: {out.text(1)[-1500:]}")
    finally:
        _stop(proc)
    assert proc.returncode == 0, err.text()[-2000:]
    return out.text(), err.text()


def _waited(stdout: str) -> float:
    return float(next(line for line in stdout.splitlines() if line.startswith("WAITED")).split()[1])


def test_close_with_no_viewer_raises_recording_error_naming_connect_after_the_file(tmp_path):
    """--connect where no viewer listens: close() raises RecordingError naming --connect and
    the URL within the documented bound; the .rrd file was flushed and is complete."""
    url, rrd = _dead_url(), tmp_path / "r.rrd"
    out, err = _recorder_script(f"record({str(rrd)!r}, RerunSinks(connect=True, url={url!r}))")
    raised = [line for line in out.splitlines() if line.startswith("RAISED")]
    assert raised and "--connect" in raised[0] and url in raised[0], out + err[-2000:]
    assert _waited(out) <= BOUND_S
    assert "Traceback" not in err
    _verify_rrd(rrd)


def test_a_signal_is_answered_while_close_waits_for_a_viewer(tmp_path):
    """A signal handler's KeyboardInterrupt comes through while close() waits for a sink that
    never answers (the wait is in slices), well before the sink's own timeout."""
    url = _dead_url()
    body = f"record({str(tmp_path / 'r.rrd')!r}, RerunSinks(connect=True, url={url!r}), alarm=0.5)"
    out, err = _recorder_script(body)
    assert "INTERRUPTED" in out, out + err[-2000:]
    assert _waited(out) < 2.0, out


def _file_size_limit(limit: int):
    """A preexec_fn: files of this process may not grow beyond ``limit`` bytes (EFBIG, as a
    full disk gives ENOSPC: the file sink's writes fail mid-recording)."""

    def limit_fsize():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return limit_fsize


def test_a_full_disk_is_a_recording_error_naming_the_file_every_time(tmp_path):
    """The file sink's writes fail mid-run (a full disk: here the file-size limit): close()
    raises RecordingError naming the file, bounded, three tries out of three (it hung in two
    of three, or printed a traceback)."""
    for i in range(3):
        rrd = tmp_path / f"full{i}.rrd"
        body = f"record({str(rrd)!r}, RerunSinks(), steps=40, images=True)"
        out, err = _recorder_script(body, preexec=_file_size_limit(200_000))
        raised = [line for line in out.splitlines() if line.startswith("RAISED")]
        assert raised and str(rrd) in raised[0], out + err[-2000:]
        assert _waited(out) <= BOUND_S
        assert "Traceback" not in err, err[-2000:]


# --- the command line ----------------------------------------------------------------------------
def _run(argv, timeout: float = 60) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.monotonic()
    res = subprocess.run(
        [str(a) for a in argv],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        timeout=timeout,
    )
    return res, time.monotonic() - t0


def test_connect_with_no_viewer_ends_bounded_with_one_line_naming_connect(tmp_path):
    """The audit's command (the Panda, 10 steps, --connect, no viewer) hung for ever in the
    recorder's flush: it must end within 30 s, without a traceback, with a line naming
    --connect and its URL, and the JSON written."""
    url, out = _dead_url(), tmp_path / "out"
    argv = [*RUN, PANDA, "--ideal-features", "--steps", "10", "--connect", "--url", url]
    res, elapsed = _run([*argv, "--out", out], timeout=60)
    assert elapsed < 30, elapsed
    assert "Traceback" not in res.stderr, res.stderr[-3000:]
    said = [line for line in res.stderr.splitlines() if "--connect" in line and url in line]
    assert len(said) == 1, res.stderr[-3000:]
    assert res.returncode != 0  # an output failed: not a silent success
    # the runner's part (scenarios/core/runner.py): the JSON is committed even though the
    # recorder raised RecordingError at its close
    summary = json.loads((out / "paper_stable.json").read_text())
    assert summary["iterations"] == 10 or summary.get("outcome")
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no lock, no partial


def test_sigterm_during_a_run_with_no_viewer_ends_it_bounded(tmp_path):
    """SIGTERM while the recorder waits for a viewer that is not there (the SDK tries for 5 s
    at the start, and the close waited for ever): the run ends as interrupted within 30 s of
    the signal, exit 130, no traceback, its JSON written."""
    url, out_dir = _dead_url(), tmp_path / "o"
    argv = [*RUN, PANDA, "--ideal-features", "--steps", "10", "--connect", "--url", url]
    proc, out, err = _start([*argv, "--out", out_dir])
    try:
        out.wait_for("predicted", proc, 60)
        time.sleep(1.0)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("SIGTERM not answered within 60 s")
        waited = time.monotonic() - t0
    finally:
        _stop(proc)
    stderr = err.text()
    assert proc.returncode == 130, stderr[-2000:]
    assert "Traceback" not in stderr, stderr[-2000:]
    assert waited < 30, waited
    assert json.loads((out_dir / "paper_stable.json").read_text())["outcome"] == "interrupted"


# --- --serve: the rerun CLI on loopback, stopped by its pid --------------------------------------
def _listening(pid: int) -> tuple[list[tuple[str, int]], list[int]]:
    """The listening TCP addresses of process ``pid`` and its descendants, and their pids."""
    psutil = pytest.importorskip("psutil")
    procs = [psutil.Process(pid), *psutil.Process(pid).children(recursive=True)]
    addrs = []
    for p in procs:
        try:
            conns = p.net_connections(kind="inet")
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        addrs += [c.laddr[:2] for c in conns if c.status == psutil.CONN_LISTEN]
    return addrs, [p.pid for p in procs]


def test_serve_listens_on_loopback_only_and_stops_its_server(tmp_path):
    """--serve starts the rerun CLI's web viewer: every listening socket of the run's process
    tree is on 127.0.0.1; the console names the URL and how long it stays up; Ctrl-C ends it
    and the server process is gone."""
    import urllib.request

    argv = [*RUN, FREE, "--steps", "30", "--serve", "--out", tmp_path / "o"]
    proc, out, err = _start(argv)
    pids: list[int] = []
    try:
        out.wait_for("Open the recording", proc, 90)  # every run has ended; the server serves
        addrs, pids = _listening(proc.pid)
        assert addrs, f"nothing listens: {out.text(1)}"
        assert all(host == "127.0.0.1" for host, _ in addrs), addrs
        said = [line for line in out.lines if "http://127.0.0.1:" in line]
        assert said and ("Ctrl-C" in said[-1] and " s" in said[-1]), out.lines
        url = said[-1].split("http://", 1)[1].split()[0]
        with urllib.request.urlopen(f"http://{url}", timeout=10) as page:  # the web viewer
            assert page.status == 200
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        assert proc.returncode == 0, err.text()[-2000:]
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [p for p in pids if _alive(p)], "a server process was left running"
        assert "Traceback" not in err.text()
    finally:
        _stop(proc)
        _kill_pids(p for p in pids if p != proc.pid)


def test_two_serves_at_once_and_a_bounded_stay(tmp_path):
    """Two --serve runs at once each get their own free ports (a second --serve was a
    traceback, "Address already in use"); --serve-seconds 0 ends each by itself."""
    argv = [*RUN, FREE, "--steps", "20", "--serve", "--serve-seconds", "0"]
    runs = [_start([*argv, "--out", tmp_path / f"o{i}"]) for i in range(2)]
    try:
        for proc, _, _ in runs:
            proc.wait(timeout=90)
        for proc, out, err in runs:
            stderr = err.text()
            assert proc.returncode == 0, stderr[-2000:]
            assert "Traceback" not in stderr and "Address already in use" not in stderr
            assert any("http://127.0.0.1:" in line for line in out.text().splitlines())
    finally:
        for proc, _, _ in runs:
            _stop(proc)


def test_serve_on_a_busy_port_is_one_line_exit_2(tmp_path):
    """--web-viewer-port on a port already taken: one line naming it, exit 2, nothing run."""
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        argv = [*RUN, FREE, "--serve", "--web-viewer-port", port, "--out", tmp_path / "o"]
        res, _ = _run(argv)
    _one_line_exit_2(res, str(port), "busy")
    assert not (tmp_path / "o").exists() or not list((tmp_path / "o").iterdir())


# --- bad sink arguments: one line, exit 2, before any work ---------------------------------------
def _one_line_exit_2(res: subprocess.CompletedProcess, *words: str) -> None:
    """Exit 2, one line on stderr holding every word, no traceback, and not argparse's
    "unrecognized arguments" (an option unknown is not an option checked)."""
    lines = [line for line in res.stderr.splitlines() if line.strip()]
    assert res.returncode == 2, res.stderr[-2000:]
    assert len(lines) == 1 and all(w in lines[0] for w in words), res.stderr[-2000:]
    assert "unrecognized arguments" not in lines[0], lines[0]
    assert "Traceback" not in res.stderr


def _refused(tmp_path: Path, *options: str, word: str) -> None:
    out = tmp_path / "out"
    res, _ = _run([*RUN, FREE, "--steps", "5", "--out", out, *options])
    _one_line_exit_2(res, word)
    assert not out.exists() or not list(out.iterdir()), "work was done before the refusal"


def test_save_into_a_missing_folder_is_refused(tmp_path):
    _refused(tmp_path, "--save", str(tmp_path / "nodir" / "x.rrd"), word="--save")


def test_save_onto_a_folder_or_a_non_rrd_is_refused(tmp_path):
    (tmp_path / "d.rrd").mkdir()
    _refused(tmp_path, "--save", str(tmp_path / "d.rrd"), word="--save")
    _refused(tmp_path, "--save", str(tmp_path / "x.txt"), word="--save")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into a mode-555 folder")
def test_save_into_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        _refused(tmp_path, "--save", str(ro / "x.rrd"), word="--save")
    finally:
        ro.chmod(0o755)


@pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="no sysfs")
def test_save_where_no_file_can_be_made_is_refused(tmp_path):
    """sysfs: no one, root included, can create a file there (a probe, not os.access)."""
    _refused(tmp_path, "--save", "/sys/x.rrd", word="--save")


@pytest.mark.parametrize(
    "url",
    ["garbage", "http://127.0.0.1:9876/proxy", "rerun+http://127.0.0.1:99999/proxy", ""],
)
def test_connect_to_a_bad_url_is_refused(tmp_path, url):
    _refused(tmp_path, "--connect", "--url", url, word="--url")


def test_a_negative_serve_time_is_refused(tmp_path):
    _refused(tmp_path, "--serve", "--serve-seconds", "-1", word="--serve-seconds")


def test_url_without_connect_is_refused(tmp_path):
    _refused(tmp_path, "--url", "rerun+http://127.0.0.1:9876/proxy", word="--connect")


def test_rerun_sinks_refuses_bad_arguments_with_configuration_errors(tmp_path):
    """The same checks for a caller with a plain argparse parser (no subprocess)."""
    import argparse

    from controllers.errors import ConfigurationError
    from scenarios.recording import add_rerun_args, rerun_sinks

    p = argparse.ArgumentParser()
    add_rerun_args(p)
    for argv in (
        ["--save", str(tmp_path / "nodir" / "x.rrd")],
        ["--connect", "--url", "garbage"],
        ["--url", "rerun+http://127.0.0.1:9876/proxy"],
    ):
        with pytest.raises(ConfigurationError):
            rerun_sinks(p.parse_args(argv))
    ok = rerun_sinks(p.parse_args(["--connect", "--url", "rerun+http://127.0.0.1:9877/proxy"]))
    assert ok.connect and ok.url == "rerun+http://127.0.0.1:9877/proxy"
    assert rerun_sinks(p.parse_args(["--save", str(tmp_path / "x.rrd")])).save == Path(
        tmp_path / "x.rrd"
    )
    assert not list(tmp_path.iterdir()), "a check left a file behind"
