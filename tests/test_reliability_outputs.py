"""The outputs of a run under a hostile audit: signals that come twice or three times, locks
that only a live process can hold, a recording that fails at its close, names too long for
the file system and a full disk. Every wait is bounded; every process started is killed by
its pid at the end."""

from __future__ import annotations

import errno
import json
import os
import re
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controllers import errors

ROOT = Path(__file__).resolve().parents[1]
RUN = [sys.executable, str(ROOT / "scenarios" / "run.py")]
CASES = ROOT / "scenarios" / "cases"
STABLE = CASES / "free_paper_stable.toml"
UNSTABLE = CASES / "free_paper_unstable.toml"
#: what a recorder's sink raises when it fails (RecordingError once the recorder has it)
RECORDING_ERROR = getattr(errors, "RecordingError", errors.IBVSError)


def _strict(path: Path) -> dict:
    def refuse(token):
        raise ValueError(f"non-standard JSON constant {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


def _case(
    tmp_path: Path, name: str, base: Path = STABLE, endless: bool = False, stem: str | None = None
) -> Path:
    """A copy of ``base`` named ``name`` (in ``<stem or name>.toml``); ``endless``: it
    converges, then dwells for ever."""
    text = re.sub(r'(?m)^name = ".*"$', f'name = "{name}"', base.read_text())
    if endless:
        text = text.replace("steps = 3000", "steps = 100000000")
        text = text.replace("dwell = 10", "dwell = 1000000000")
    p = tmp_path / f"{stem or name}.toml"
    p.write_text(text)
    return p


def _dot_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def _verify_rrd(path: Path) -> None:
    rerun = Path(sys.executable).with_name("rerun")
    res = subprocess.run(
        [str(rerun), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr[-500:]


def _main(argv) -> int:
    from scenarios.core import run_files

    return run_files.main([str(a) for a in argv])


class _Lines:
    """The lines a pipe has given so far (read by a daemon thread, so no read ever blocks)."""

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


def _kill(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


# --- 1. double (and triple) signals -----------------------------------------------------------
SIGNAL_SERIES = [
    (("SIGTERM", "SIGTERM"), 0.02, False),
    (("SIGTERM", "SIGTERM"), 0.03, True),
    (("SIGTERM", "SIGTERM"), 0.06, False),
    (("SIGINT", "SIGTERM", "SIGHUP"), 0.03, True),
    (("SIGTERM", "SIGTERM"), 0.15, True),
]


def test_repeated_signals_end_the_run_once_with_exit_130_and_a_true_message(tmp_path):
    """The first signal ends the loop; the others (20-150 ms later, while the recorder closes
    and the outputs are committed) change nothing: exit 130, a complete strict JSON saying
    ``interrupted``, a valid recording, and a message that names exactly what exists."""
    runs = []
    try:
        for i, (sigs, gap, record) in enumerate(SIGNAL_SERIES):
            out = tmp_path / f"o{i}"
            out.mkdir()
            (out / "endless.json").write_text('{"outcome": "old"}')
            argv = [*RUN, str(_case(tmp_path, "endless", endless=True)), "--out", str(out)]
            argv += ["--image-every", "5"] if record else ["--no-record"]
            proc = subprocess.Popen(
                argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
            )
            runs.append((proc, _Lines(proc.stdout), _Lines(proc.stderr), out, sigs, gap, record))
        deadline = time.monotonic() + 120
        for proc, stdout, stderr, out, *_, record in runs:  # wait until each loop runs
            while not (
                (out / ".endless.lock").exists()
                and any("predicted" in line for line in stdout.lines)
                and (not record or any(p.name.endswith(".partial.rrd") for p in out.iterdir()))
            ):
                assert proc.poll() is None, stderr.text()
                assert time.monotonic() < deadline, "the run never started its loop"
                time.sleep(0.05)
        time.sleep(1.0)
        for proc, *_, sigs, gap, _record in runs:
            for k, name in enumerate(sigs):
                if k:
                    time.sleep(gap)
                proc.send_signal(getattr(signal, name))
        faults = []  # every run's departures from the contract, reported together
        for proc, _stdout, stderr, out, sigs, gap, record in runs:
            proc.wait(timeout=120)
            err = stderr.text()
            said = [line for line in err.splitlines() if "interrupted" in line]
            claimed = {
                Path(p)
                for line in said
                for p in re.findall(re.escape(str(out)) + r"/[^\s,;()]+", line)
            }
            json_path, rrd_path = out / "endless.json", out / "endless.rrd"
            try:
                summary = _strict(json_path)
            except (OSError, ValueError) as exc:
                summary = {"missing": repr(exc)}
            checks = {
                "exit 130": proc.returncode == 130,
                "no traceback": "Traceback" not in err,
                "one message": len(said) == 1,
                "JSON says interrupted": summary.get("outcome") == "interrupted"
                and summary.get("interrupted") is True
                and isinstance(summary.get("iterations"), int),
                "recording iff recorded": rrd_path.exists() == record,
                "claims exist": all(p.exists() for p in claimed),
                "names the JSON": json_path in claimed,
                "names the recording iff recorded": (rrd_path in claimed) == record,
                "no dot-file": _dot_files(out) == [],
            }
            bad = [k for k, ok in checks.items() if not ok]
            if bad:
                seen = {k: summary.get(k) for k in ("outcome", "iterations", "error", "missing")}
                faults.append(
                    (sigs, gap, record, proc.returncode, os.listdir(out), seen, bad, err[-900:])
                )
            elif record:
                _verify_rrd(rrd_path)
        assert faults == [], "\n".join(map(str, faults))
    finally:
        for proc, *_ in runs:
            _kill(proc)


def test_signals_held_holds_a_signal_another_thread_receives_until_the_section_ends():
    """The commit's renames are held against a process-directed signal even when the kernel
    hands it to a thread that does not block it (Rerun has several): the main thread's
    handler runs once, after the section."""
    from scenarios.core.outputs import signals_held

    seen = []
    go = threading.Event()

    def kill_when_told():
        go.wait(10)
        os.kill(os.getpid(), signal.SIGTERM)

    old = signal.signal(signal.SIGTERM, lambda signum, frame: seen.append(signum))
    helper = threading.Thread(target=kill_when_told, daemon=True)
    helper.start()  # before the section: its signal mask does not block SIGTERM
    try:
        with signals_held():
            go.set()
            helper.join(10)
            for _ in range(200):  # give Python every chance to run the handler now
                time.sleep(0.001)
            inside = list(seen)
        time.sleep(0.05)
        after = list(seen)
    finally:
        signal.signal(signal.SIGTERM, old)
    assert inside == [] and after == [signal.SIGTERM]


def test_an_interruption_before_the_commit_says_nothing_was_written(tmp_path, capsys, monkeypatch):
    """Interrupted during the set-up: exit 130, the previous outputs untouched, and a message
    that does not claim outputs that were not written."""
    from scenarios.core import runner

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "prepare", interrupted)
    out = tmp_path / "o"
    out.mkdir()
    (out / "free_paper_unstable.json").write_text('{"outcome": "old"}')
    assert _main([UNSTABLE, "--out", out, "--steps", "10"]) == 130
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "nothing written" in err, err
    assert str(out / "free_paper_unstable.json") not in err
    assert _strict(out / "free_paper_unstable.json") == {"outcome": "old"}
    assert sorted(p.name for p in out.iterdir()) == ["free_paper_unstable.json"]


# --- 2. locks only a live process can hold ----------------------------------------------------
@pytest.mark.parametrize("content", ["own", "1", "", "garbage"])
def test_a_lock_file_no_live_process_holds_does_not_block(tmp_path, content):
    """The lock is the kernel's (flock), not the pid in the file: a file naming this very
    process (a container's pid 1 after a SIGKILL) or pid 1 is no live holder."""
    out = tmp_path / "o"
    out.mkdir()
    pid = str(os.getpid()) if content == "own" else content
    (out / ".free_paper_unstable.lock").write_text(pid)
    assert _main([UNSTABLE, "--out", out, "--steps", "10", "--no-record"]) == 0
    assert _strict(out / "free_paper_unstable.json")["iterations"] == 10
    assert _dot_files(out) == []


def test_a_lock_held_by_a_live_process_blocks_in_one_line(tmp_path, capsys):
    """A live process holding the kernel lock blocks the run, whatever the file says (here:
    nothing), with one line and before any work."""
    out = tmp_path / "o"
    out.mkdir()
    lock = out / ".free_paper_unstable.lock"
    code = (
        "import fcntl, os, sys, time\n"
        "fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)\n"
        "fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
        "print('locked', flush=True)\n"
        "time.sleep(120)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(lock)], stdout=subprocess.PIPE, text=True
    )
    try:
        ready, _, _ = select.select([holder.stdout], [], [], 30)
        assert ready and holder.stdout.readline().strip() == "locked"
        assert _main([UNSTABLE, "--out", out, "--steps", "10", "--no-record"]) == 2
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and "another run" in err, err
        assert "ConfigurationError" in err and "Traceback" not in err
        assert sorted(p.name for p in out.iterdir()) == [lock.name]  # no work was done
    finally:
        _kill(holder)
    # the holder is dead: the kernel released its lock, the next run takes it
    assert _main([UNSTABLE, "--out", out, "--steps", "10", "--no-record"]) == 0
    assert _dot_files(out) == []


def test_stale_partial_files_of_dead_writers_are_removed_when_the_lock_is_taken(tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    stale = [
        ".free_paper_unstable.12345.partial.rrd",
        ".free_paper_unstable.12345.partial.json",
        f".free_paper_unstable.{os.getpid()}.partial.json",  # a former process with our pid
    ]
    for name in stale:
        (out / name).write_bytes(b"left by a killed run")
    others = [".other.12345.partial.rrd", ".free_paper_unstable.x.12345.partial.rrd"]
    for name in others:
        (out / name).write_bytes(b"another scenario's")
    assert _main([UNSTABLE, "--out", out, "--steps", "10", "--no-record"]) == 0
    assert _dot_files(out) == sorted(others)


def test_a_run_killed_with_sigkill_leaves_nothing_that_blocks_or_stays(tmp_path):
    """A SIGKILL leaves its lock file and its partial recording: the next run of the name
    takes the lock (the kernel released it) and removes the partial."""
    out = tmp_path / "o"
    proc = subprocess.Popen(
        [*RUN, str(_case(tmp_path, "endless", endless=True)), "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=_env(),
    )
    try:
        deadline = time.monotonic() + 120
        while not (out.exists() and any(p.suffix == ".rrd" for p in out.iterdir())):
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.3)
    finally:
        _kill(proc)
    assert (out / ".endless.lock").exists()  # what a SIGKILL leaves
    assert any(p.name.endswith(".partial.rrd") for p in out.iterdir())
    short = tmp_path / "short"
    short.mkdir()
    assert _main([_case(short, "endless", base=UNSTABLE), "--out", out, "--steps", "10"]) == 0
    assert _dot_files(out) == []
    _verify_rrd(out / "endless.rrd")


# --- 3. the JSON is written even if the recording fails ---------------------------------------
class _FailingRecorder:
    """A recorder observer whose sink fails at ``where`` (``step``: the 5th step; ``end``: the
    close, where Rerun flushes)."""

    def __init__(self, path: Path, where: str, exc: BaseException) -> None:
        self.path, self.where, self.exc, self.steps = Path(path), where, exc, 0

    def start(self, setup) -> None:
        self.path.write_bytes(b"a partial recording")

    def step(self, rec) -> None:
        self.steps += 1
        if self.where == "step" and self.steps == 5:
            raise self.exc

    def end(self, result) -> None:
        if self.where == "end":
            raise self.exc

    def explore_step(self, step) -> None:
        self.step(step)

    def refused(self, ex) -> None:
        pass

    def servo_phase(self, setup, ex) -> None:
        pass


@pytest.mark.parametrize(
    "case, where, exc",
    [
        ("free_paper_unstable", "end", RECORDING_ERROR("the sink timed out")),
        ("free_paper_unstable", "end", OSError(errno.EIO, "Input/output error")),
        ("free_paper_unstable", "step", OSError(errno.ENOSPC, "No space left on device")),
        ("free_paper_unstable", "step", RECORDING_ERROR("the viewer went away")),
        ("rescue_offline", "end", RECORDING_ERROR("the sink timed out")),
    ],
)
def test_a_failing_recording_still_commits_the_json_and_exits_1(
    tmp_path, capsys, monkeypatch, case, where, exc
):
    from scenarios.core import runner

    monkeypatch.setattr(
        runner, "_recorder", lambda plan, opts, rig, path: _FailingRecorder(path, where, exc)
    )
    out = tmp_path / "o"
    out.mkdir()
    (out / f"{case}.rrd").write_bytes(b"an older recording")
    (out / f"{case}.json").write_text('{"outcome": "old"}')
    argv = [CASES / f"{case}.toml", "--out", out, "--steps", "20"]
    argv += ["--ideal-features"] if case.startswith("rescue") else []
    assert _main(argv) == 1
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "recording" in lines[0] and type(exc).__name__ in lines[0], err
    assert str(out / f"{case}.json") in lines[0]  # it says what was written
    summary = _strict(out / f"{case}.json")
    assert summary["outcome"] != "old" and summary["outcome"] != "error"
    assert not (out / f"{case}.rrd").exists()  # neither the failed one nor the older one
    assert _dot_files(out) == []


# --- 4. names and disks -----------------------------------------------------------------------
def _name_max(folder: Path) -> int:
    try:
        return os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _longest_name(folder: Path) -> int:
    """The longest ASCII scenario name whose temporary files fit ``folder``'s file system."""
    return _name_max(folder) - len(".." + "9" * 10 + ".partial.json")


def _exit_status(call) -> int:
    try:
        return call()
    except SystemExit as stop:
        return stop.code


@pytest.mark.parametrize("how", ["scenario", "file"])
def test_a_name_too_long_for_its_temporary_files_is_refused_before_any_work(tmp_path, capsys, how):
    """A name whose ``.<name>.<pid>.partial.json`` exceeds NAME_MAX (bytes): one line, exit 2,
    nothing made. "file": 80 letters of 3 bytes (240 bytes, within the scenario file's cap of
    100 characters; its lock file fits, its temporaries do not)."""
    import dataclasses

    from scenarios.core import run_files
    from scenarios.core.cli import run_scenarios
    from scenarios.core.scenario_file import load_scenario

    out = tmp_path / "o"
    if how == "file":
        case = _case(tmp_path, "中" * 80, base=UNSTABLE, stem="wide")
        code = _exit_status(lambda: _main([case, "--out", out, "--steps", "5"]))
    else:
        long_name = "n" * (_longest_name(tmp_path) + 1)
        scn = dataclasses.replace(load_scenario(UNSTABLE), name=long_name)
        p = run_files.parser("test", with_files=False)
        args = p.parse_args(["--out", str(out), "--steps", "5"])
        code = _exit_status(lambda: run_scenarios(p, [scn], args))
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert "too long" in err and "Traceback" not in err
    assert not out.exists() or list(out.iterdir()) == []


def test_the_longest_name_that_fits_runs_and_one_more_byte_is_refused_by_the_library(tmp_path):
    import dataclasses

    from scenarios.core.outputs import OutputFiles
    from scenarios.core.runner import RunOptions, run
    from scenarios.core.scenario_file import load_scenario

    longest = _longest_name(tmp_path)
    scn = load_scenario(UNSTABLE)
    out = tmp_path / "o"
    with pytest.raises(errors.ConfigurationError, match="too long"):
        run(dataclasses.replace(scn, name="n" * (longest + 1)), RunOptions(out=out, steps=5))
    assert not out.exists() or list(out.iterdir()) == []
    with pytest.raises(errors.ConfigurationError, match="too long"):
        OutputFiles(tmp_path, "x" * (longest + 1), True)
    res = run(dataclasses.replace(scn, name="n" * longest), RunOptions(out=out, steps=5))
    assert res.json_path.exists() and res.rrd_path.exists()
    assert _dot_files(out) == []


@pytest.mark.parametrize("record", [False, True])
def test_a_full_disk_at_the_commit_is_one_line_exit_1_and_the_lock_is_released(
    tmp_path, capsys, monkeypatch, record
):
    out = tmp_path / "o"
    out.mkdir()
    (out / "free_paper_unstable.json").write_text('{"outcome": "old"}')
    write_text = Path.write_text

    def full(self, *args, **kwargs):
        if self.name.endswith(".partial.json"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(self))
        return write_text(self, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full)
    argv = [UNSTABLE, "--out", out, "--steps", "10"] + ([] if record else ["--no-record"])
    assert _main(argv) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "No space left" in err, err
    assert "Traceback" not in err
    assert _dot_files(out) == []  # the lock released, no partial left
    assert _strict(out / "free_paper_unstable.json") == {"outcome": "old"}  # untouched
    assert not (out / "free_paper_unstable.rrd").exists()
