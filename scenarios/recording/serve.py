"""``--serve``: the ``rerun`` CLI (the binary of the ``rerun_cli`` package) as a web viewer and a
gRPC server on 127.0.0.1 only, a subprocess started and stopped by its pid.

The SDK's own web viewer (``rr.serve_web_viewer``) listens on 0.0.0.0:9090, takes no bind
address, and its gRPC server closes with the run. Instead, the first recording that needs it
starts ``rerun --serve-web --bind 127.0.0.1 --port G --web-viewer-port W`` (G, W: free ports, or
W from ``--web-viewer-port``); the recordings stream to ``rerun+http://127.0.0.1:G/proxy`` and the
server keeps them for viewers that come late. It is stopped by its pid (SIGTERM, SIGKILL after
:data:`STOP_TIMEOUT_S`) by :func:`.sinks.teardown` once the runs have ended and
``--serve-seconds`` have passed (or Ctrl-C), and at the latest when the process exits (atexit;
on Linux the kernel also stops it if this process dies).
"""

from __future__ import annotations

import atexit
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from urllib.parse import quote

from controllers.errors import ConfigurationError, RecordingError
from scenarios.recording.streams import SLICE_S

#: seconds the server stays up after the runs (``--serve-seconds``; Ctrl-C stops it sooner)
SERVE_SECONDS = 600.0
#: seconds the rerun CLI gets to listen on both its ports
START_TIMEOUT_S = 30.0
#: seconds it gets to exit after SIGTERM before SIGKILL
STOP_TIMEOUT_S = 5.0
HOST = "127.0.0.1"


def rerun_binary() -> Path:
    """The ``rerun`` executable shipped in the ``rerun_cli`` package (``RERUN_CLI_PATH``
    overrides it, as in ``rerun_cli``)."""
    if os.environ.get("RERUN_CLI_PATH"):
        return Path(os.environ["RERUN_CLI_PATH"])
    import rerun_cli

    return Path(rerun_cli.__file__).with_name("rerun" + (".exe" if os.name == "nt" else ""))


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (the kernel's pick)."""
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def check_port(port: int, option: str = "--web-viewer-port") -> int:
    """A port that can be listened on at 127.0.0.1 (0: a free one will be picked), else
    ConfigurationError naming ``option`` (checked before any work)."""
    if not 0 <= port <= 65535:
        raise ConfigurationError(f"{option} {port}: a TCP port is 0 … 65535")
    if port:
        with socket.socket() as s:
            try:
                s.bind((HOST, port))
            except OSError as exc:
                raise ConfigurationError(
                    f"{option} {port}: {HOST}:{port} is busy ({exc.strerror}); "
                    "choose another port, or leave the option out for a free one"
                ) from None
    return port


def _answers(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(SLICE_S)
        return s.connect_ex((HOST, port)) == 0


def _die_with_parent() -> None:  # runs in the child, before exec (Linux: PR_SET_PDEATHSIG)
    if _PRCTL is not None:
        _PRCTL(1, signal.SIGTERM)


def _prctl():
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()


class ViewerServer:
    """The rerun CLI serving a web viewer and gRPC on 127.0.0.1 (module docstring); made by
    :meth:`start`, ended by :meth:`stop` (idempotent)."""

    def __init__(self, web_port: int = 0) -> None:
        self.web_port = int(web_port)
        self.grpc_port = 0
        self.process: subprocess.Popen | None = None
        self._log = None

    @property
    def grpc_url(self) -> str:
        return f"rerun+http://{HOST}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str:
        return f"http://{HOST}:{self.web_port}/?url={quote(self.grpc_url, safe='')}"

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def start(self, seconds: float) -> ViewerServer:
        """Start the server and wait until both ports answer, at most
        :data:`START_TIMEOUT_S`; RecordingError if it exits or does not listen in time."""
        self.web_port = self.web_port or free_port()
        self.grpc_port = free_port()
        while self.grpc_port == self.web_port:
            self.grpc_port = free_port()
        binary = rerun_binary()
        if not binary.is_file():
            raise RecordingError(f"--serve: the rerun CLI is missing ({binary})")
        self._log = tempfile.TemporaryFile(mode="w+b")
        argv = [str(binary), "--serve-web", "--bind", HOST, "--port", str(self.grpc_port)]
        argv += ["--web-viewer-port", str(self.web_port), "--server-memory-limit", "1GiB"]
        self.process = subprocess.Popen(
            argv,
            stdin=subprocess.DEVNULL,
            stdout=self._log,
            stderr=self._log,
            start_new_session=True,  # Ctrl-C in the terminal is for this process, not the server
            # one libc call in the child; only from the main thread (the signal follows the
            # thread that started the child, and a worker thread may end before the process)
            preexec_fn=_die_with_parent
            if threading.current_thread() is threading.main_thread()
            else None,
        )
        atexit.register(self.stop)
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (_answers(self.grpc_port) and _answers(self.web_port)):
            if self.process.poll() is not None:
                why = self._last_line()
                self.stop()
                raise RecordingError(f"--serve: the rerun viewer server exited: {why}")
            if time.monotonic() > deadline:
                self.stop()
                raise RecordingError(f"--serve: no viewer server within {START_TIMEOUT_S:g} s")
            time.sleep(SLICE_S)
        print(
            f"--serve: the web viewer is at {self.web_url} ({HOST} only, pid {self.pid}); "
            f"up while the runs last and {seconds:g} s after (--serve-seconds), Ctrl-C stops it",
            flush=True,
        )
        return self

    def _last_line(self) -> str:
        if self._log is None:
            return "no output"
        self._log.seek(0)
        lines = [ln for ln in self._log.read().decode(errors="replace").splitlines() if ln.strip()]
        text = lines[-1] if lines else f"exit status {self.process.returncode}"
        return " ".join(text.split())[-300:]

    def stop(self) -> None:
        """SIGTERM to the server's pid, SIGKILL after :data:`STOP_TIMEOUT_S`; waits for it, in
        slices (bounded)."""
        proc, self.process = self.process, None
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            deadline = time.monotonic() + STOP_TIMEOUT_S
            while proc.poll() is None and time.monotonic() < deadline:
                time.sleep(SLICE_S / 2)
            if proc.poll() is None:
                proc.kill()
                proc.wait(timeout=STOP_TIMEOUT_S)
        if self._log is not None:
            self._log.close()
            self._log = None
        atexit.unregister(self.stop)


_SERVER: list[ViewerServer] = []  # the one server of this process, once started


def shared_server(web_port: int, seconds: float) -> ViewerServer:
    """This process's viewer server, started by the first recording that asks (every later
    recording, e.g. of run_all, streams to the same one)."""
    if not _SERVER or _SERVER[0].process is None or _SERVER[0].process.poll() is not None:
        if _SERVER:
            _SERVER[0].stop()  # it died: a new one, on new ports (its URL is printed)
        _SERVER[:] = [ViewerServer(web_port).start(seconds)]
    return _SERVER[0]


def serve_until(seconds: float) -> None:
    """After the runs: keep this process's server up for ``seconds`` (Ctrl-C, or a SIGTERM
    the command line maps to it, ends the wait), then stop it by its pid."""
    if not _SERVER or _SERVER[0].process is None:
        print("--serve: no recording was made (--no-record?), nothing was served", flush=True)
        return
    server = _SERVER[0]
    try:
        if seconds > 0:
            until = time.strftime("%H:%M:%S", time.localtime(time.time() + seconds))
            print(
                f"serving the recordings at {server.web_url} for {seconds:g} s more "
                f"(until {until}); Ctrl-C stops it",
                flush=True,
            )
            deadline = time.monotonic() + seconds
            while time.monotonic() < deadline and server.process.poll() is None:
                time.sleep(min(SLICE_S * 5, max(deadline - time.monotonic(), 0)))
    except KeyboardInterrupt:
        print("Ctrl-C: stopping the viewer server", flush=True)
    finally:
        pid = server.pid
        server.stop()
        print(f"the viewer server (pid {pid}) stopped", flush=True)
