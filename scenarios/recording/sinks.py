"""Where a recording goes and how it gets there. Rerun's script conventions: :func:`add_rerun_args`
adds ``--save``, ``--connect``, ``--serve`` (``rr.script_add_args``); :func:`rerun_sinks` turns
them into :class:`RerunSinks`, which a recorder streams to beside its default ``.rrd``;
:func:`teardown` is ``rr.script_teardown``. A recorder logs through a :class:`Worker` (a thread,
so the control loop only hands over arrays).
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from controllers.errors import ConfigurationError


@dataclass(frozen=True)
class RerunSinks:
    """Where a recording goes beside its ``.rrd`` in --out: another file (``save``), a running
    viewer (``connect``, at ``url``), a gRPC + web viewer served on 127.0.0.1 (``serve``)."""

    save: Path | None = None
    connect: bool = False
    url: str | None = None
    serve: bool = False

    def sinks(self, rrd_path: Path) -> list:
        """The Rerun sinks of a recording written to ``rrd_path``: that file first, then these."""
        out = [rr.FileSink(str(rrd_path))]
        if self.save is not None and Path(self.save).resolve() != Path(rrd_path).resolve():
            out.append(rr.FileSink(str(self.save)))
        if self.connect:
            out.append(rr.GrpcSink(self.url))
        if self.serve:
            out.append(rr.GrpcServerSink(bind_ip="127.0.0.1"))
        return out


#: the default: the recording's own .rrd file only
RRD_ONLY = RerunSinks()


def add_rerun_args(parser) -> None:
    """Rerun's own script options (``rr.script_add_args``: --save, --connect, --url, --serve,
    --stdout, --headless) on a scenario script's parser. Call it once, in the parser's
    builder; :func:`rerun_sinks` reads them."""
    rr.script_add_args(parser)


def rerun_sinks(args) -> RerunSinks:
    """The :class:`RerunSinks` of parsed arguments (absent options: the default .rrd only).
    ``--stdout`` is refused: the scripts print their results on stdout."""
    if getattr(args, "stdout", False):
        raise ConfigurationError("--stdout is not supported (results go to stdout); use --save")
    save = getattr(args, "save", None)
    if save is not None and Path(save).suffix != ".rrd":
        raise ConfigurationError(f"--save must name a .rrd file, got {save}")
    return RerunSinks(
        save=None if save is None else Path(save),
        connect=bool(getattr(args, "connect", False)),
        url=getattr(args, "url", None),
        serve=bool(getattr(args, "serve", False)),
    )


def teardown(args) -> None:
    """``rr.script_teardown``: with --serve, open the web viewer and keep serving until Ctrl-C."""
    if getattr(args, "serve", False):
        rr.serve_web_viewer(open_browser=False, connect_to="rerun+http://127.0.0.1:9876/proxy")
        print("serving the recordings at rerun+http://127.0.0.1:9876/proxy (Ctrl-C ends)")
    rr.script_teardown(args)


class Worker:
    """Runs jobs (a function and its argument) one after the other, in the order handed over:
    in a daemon thread named ``name`` (``threaded``), or at once in the caller's thread. The
    first job that raises stops nothing but is raised again at the next :meth:`submit`, and
    returned by :meth:`join`. At most ``depth`` jobs wait; :meth:`submit` blocks beyond."""

    def __init__(self, threaded: bool = True, depth: int = 64, name: str = "rerun-recorder"):
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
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
        else:
            self._queue.put((job, item))

    def join(self) -> BaseException | None:
        """Wait for the jobs handed over, stop the thread; the first error of a job, if any."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        return self.error

    def _work(self) -> None:
        while (job := self._queue.get()) is not None:
            try:
                job[0](job[1])
            except BaseException as exc:  # surfaced to the caller at the next submit/join
                self.error = self.error or exc
