"""Where a recording goes and how it gets there. :func:`add_rerun_args` adds Rerun's script
options (``--save``, ``--connect``, ``--url``, ``--serve``; the names of ``rr.script_add_args``)
and ``--serve-seconds``, ``--web-viewer-port``; :func:`rerun_sinks` checks them before any work
(a bad one is a ConfigurationError: one line, exit 2) and turns them into :class:`RerunSinks`,
the :class:`~.streams.Target` list a recorder writes beside its default ``.rrd``;
:func:`teardown` ends ``--serve`` (:mod:`.serve`). A recorder logs through a :class:`Worker` (a
thread, so the control loop only hands over arrays); every wait on it is bounded.
"""

from __future__ import annotations

import argparse
import math
import os
import queue
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from controllers.errors import ConfigurationError, RecordingError
from scenarios.recording.serve import SERVE_SECONDS, check_port, serve_until, shared_server
from scenarios.recording.streams import SLICE_S, Target

#: the viewer ``--connect`` streams to without ``--url`` (``uv run rerun`` listens there)
DEFAULT_URL = "rerun+http://127.0.0.1:9876/proxy"
#: seconds the worker thread may take to catch up (to take one more step when 64 wait, or to
#: log the steps still queued at close); beyond, RecordingError
WORKER_TIMEOUT_S = 60.0


@dataclass(frozen=True)
class RerunSinks:
    """Where a recording goes beside its ``.rrd`` in --out: another file (``save``), a running
    viewer (``connect``, at ``url``; None: :data:`DEFAULT_URL`), a web viewer served on
    127.0.0.1 by the rerun CLI (``serve``, on ``web_viewer_port``, 0: a free one, kept up
    ``serve_seconds`` after the runs)."""

    save: Path | None = None
    connect: bool = False
    url: str | None = None
    serve: bool = False
    serve_seconds: float = SERVE_SECONDS
    web_viewer_port: int = 0

    def targets(self, rrd_path: Path) -> list[Target]:
        """The sinks of a recording written to ``rrd_path``: that file first, then these (the
        first recording with ``serve`` starts this process's viewer server)."""
        rrd_path = Path(rrd_path)
        out = [Target(f"the recording {rrd_path}", path=rrd_path)]
        if self.save is not None and Path(self.save).resolve() != rrd_path.resolve():
            out.append(Target(f"--save {self.save}", path=Path(self.save)))
        if self.connect:
            url = self.url or DEFAULT_URL
            out.append(Target(f"--connect {url}", url=url))
        if self.serve:
            server = shared_server(self.web_viewer_port, self.serve_seconds)
            out.append(Target(f"--serve {server.grpc_url}", url=server.grpc_url))
        return out


#: the default: the recording's own .rrd file only
RRD_ONLY = RerunSinks()


def add_rerun_args(parser) -> None:
    """Rerun's script options on a scenario script's parser (the names and meanings of
    ``rr.script_add_args``, with --serve on 127.0.0.1 only) and the two of --serve. Call it
    once, in the parser's builder; :func:`rerun_sinks` checks and reads them."""
    g = parser.add_argument_group("where the recording also goes (Rerun)")
    g.add_argument(
        "--save", metavar="FILE.rrd", default=None, help="also write it to this .rrd file"
    )
    g.add_argument(
        "--connect", action="store_true", help="also stream it to a running viewer (--url)"
    )
    g.add_argument("--url", default=None, help=f"the viewer of --connect (default: {DEFAULT_URL})")
    g.add_argument(
        "--serve",
        action="store_true",
        help="serve it in a web viewer on 127.0.0.1 (the rerun CLI, free ports)",
    )
    g.add_argument(
        "--serve-seconds",
        type=float,
        default=None,
        metavar="S",
        help=f"keep --serve's viewer up S s after the runs (default {SERVE_SECONDS:g}; "
        "Ctrl-C stops it)",
    )
    g.add_argument(
        "--web-viewer-port",
        type=int,
        default=None,
        metavar="PORT",
        help="the web viewer's port for --serve (default: a free one)",
    )
    # rr.script_add_args' other two: --stdout is refused (the results go to stdout), --headless
    # changes nothing (no viewer is ever spawned)
    g.add_argument("--stdout", action="store_true", help=argparse.SUPPRESS)
    g.add_argument("--headless", action="store_true", help=argparse.SUPPRESS)


def check_save_path(text) -> Path:
    """``--save``'s file: a .rrd name in a folder that exists and where a file can be made (a
    real probe, not os.access, which root and read-only mounts get wrong), or an existing
    file that can be written. ConfigurationError otherwise."""
    if not str(text).strip():
        raise ConfigurationError("--save must name a .rrd file, got an empty path")
    p = Path(text)
    if p.suffix != ".rrd":
        raise ConfigurationError(f"--save must name a .rrd file, got {text}")
    problem = _save_problem(p)
    if problem:
        raise ConfigurationError(f"--save {text}: {problem}")
    return p


def _save_problem(p: Path) -> str | None:
    try:
        if p.is_dir():
            return "is a folder, not a file"
        folder = p.parent
        if not folder.exists():
            return f"the folder {folder} does not exist"
        if not folder.is_dir():
            return f"{folder} is not a folder"
        if p.exists():
            os.close(os.open(p, os.O_WRONLY | os.O_APPEND))  # writable, left as it is
        else:
            fd, probe = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".probe", dir=folder)
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        return f"no file can be written there ({exc.strerror or exc})"
    except ValueError as exc:  # a NUL byte, …
        return f"not a usable path ({exc})"
    return None


def check_url(url: str) -> str:
    """A Rerun gRPC URL (``rerun+http://HOST:PORT/proxy``, as the SDK parses it: no
    connection is made), else ConfigurationError naming --url."""
    try:
        rr.GrpcSink(url)
    except (RuntimeError, ValueError, TypeError) as exc:
        why = " ".join(str(exc).split())
        raise ConfigurationError(
            f"--url {url!r}: not a Rerun viewer URL ({why}); e.g. {DEFAULT_URL}"
        ) from None
    return url


def rerun_sinks(args) -> RerunSinks:
    """The :class:`RerunSinks` of parsed arguments (absent options: the default .rrd only),
    every one checked before any work: ConfigurationError for ``--stdout`` (the scripts print
    their results on stdout), a ``--save`` that cannot be written (:func:`check_save_path`), a
    ``--url`` that is not a Rerun URL or comes without ``--connect``, ``--serve-seconds`` not
    a finite number ≥ 0, a busy ``--web-viewer-port``, and either without ``--serve``."""
    if getattr(args, "stdout", False):
        raise ConfigurationError("--stdout is not supported (results go to stdout); use --save")
    save, url = getattr(args, "save", None), getattr(args, "url", None)
    connect, serve = bool(getattr(args, "connect", False)), bool(getattr(args, "serve", False))
    seconds, port = getattr(args, "serve_seconds", None), getattr(args, "web_viewer_port", None)
    if url is not None and not connect:
        raise ConfigurationError(f"--url {url} without --connect: add --connect to stream there")
    for given, option in ((seconds, "--serve-seconds"), (port, "--web-viewer-port")):
        if given is not None and not serve:
            raise ConfigurationError(f"{option} without --serve: add --serve")
    if seconds is not None and not (math.isfinite(seconds) and seconds >= 0):
        raise ConfigurationError(f"--serve-seconds must be a finite number ≥ 0, got {seconds}")
    return RerunSinks(
        save=None if save is None else check_save_path(save),
        connect=connect,
        url=None if not connect else check_url(DEFAULT_URL if url is None else url),
        serve=serve,
        serve_seconds=SERVE_SECONDS if seconds is None else float(seconds),
        web_viewer_port=0 if port is None else check_port(int(port)),
    )


def teardown(args) -> None:
    """After the runs: with --serve, keep the viewer server up ``--serve-seconds`` (Ctrl-C, or
    SIGTERM as the command line maps it, ends the wait), then stop it by its pid. Bounded
    (``rr.script_teardown`` waited for ever)."""
    if getattr(args, "serve", False):
        seconds = getattr(args, "serve_seconds", None)
        serve_until(SERVE_SECONDS if seconds is None else float(seconds))


class Worker:
    """Runs jobs (a function and its argument) one after the other, in the order handed over:
    in a daemon thread named ``name`` (``threaded``), or at once in the caller's thread. The
    first job that raises stops nothing but is raised again at the next :meth:`submit`, and
    returned by :meth:`join`. At most ``depth`` jobs wait; :meth:`submit` blocks beyond, for
    at most :data:`WORKER_TIMEOUT_S`. Every wait is in slices (signals are answered)."""

    def __init__(self, threaded: bool = True, depth: int = 64, name: str = "rerun-recorder"):
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._depth = depth
        self._thread = None
        if threaded:
            self._thread = threading.Thread(target=self._work, name=name, daemon=True)
            self._thread.start()

    def submit(self, job, item) -> None:
        """Run ``job(item)`` after the jobs handed over before it."""
        if self.error is not None:
            raise self.error
        if self._thread is None:
            job(item)
        elif not self._put((job, item)):
            raise self.error

    def _put(self, entry) -> bool:
        """Queue ``entry`` within :data:`WORKER_TIMEOUT_S`; False (and :attr:`error` set) if
        the worker died or did not make room in time."""
        deadline = time.monotonic() + WORKER_TIMEOUT_S
        while True:
            try:
                self._queue.put(entry, timeout=SLICE_S)
                return True
            except queue.Full:
                if self.error is None and not self._thread.is_alive():
                    self.error = RecordingError("the recorder's worker thread stopped")
                elif self.error is None and time.monotonic() > deadline:
                    self.error = RecordingError(
                        f"the recorder's worker thread fell {self._depth} steps behind and did "
                        f"not catch up within {WORKER_TIMEOUT_S:g} s"
                    )
                if self.error is not None:
                    return False

    def join(self) -> BaseException | None:
        """Wait for the jobs handed over (at most :data:`WORKER_TIMEOUT_S`), stop the thread;
        the first error of a job, if any (a RecordingError if the thread did not finish)."""
        thread = self._thread
        if thread is not None:
            self._thread = None
            deadline = time.monotonic() + WORKER_TIMEOUT_S
            if self._put_stop(thread, deadline):
                while thread.is_alive() and time.monotonic() < deadline:
                    thread.join(SLICE_S)
            if thread.is_alive() and self.error is None:
                self.error = RecordingError(
                    f"the recorder's worker thread did not finish within {WORKER_TIMEOUT_S:g} s"
                )
        return self.error

    def _put_stop(self, thread, deadline: float) -> bool:
        while time.monotonic() < deadline:
            try:
                self._queue.put(None, timeout=SLICE_S)
                return True
            except queue.Full:
                if not thread.is_alive():
                    return False
        return False

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            try:
                job[0](job[1])
            except BaseException as exc:  # surfaced to the caller at the next submit/join
                self.error = self.error or exc
