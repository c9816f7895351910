"""One recording written to several sinks, with every wait bounded and signals answered.

Each sink (the run's .rrd file, ``--save``'s copy, a ``--connect`` viewer, the ``--serve``
server) gets its own ``rr.RecordingStream`` with the same application and recording id (a viewer
sees one recording), so a sink that fails or never answers is known by its name and cannot hold
the others back: :meth:`Streams.close` flushes and closes the files first, then the viewers.

Every call that can wait on a sink (``set_sinks``: the SDK tries a gRPC connection for 5 s;
``flush``: without a timeout it waits for as long as a viewer does not answer, forever;
``disconnect``) runs in a daemon thread that the caller joins in slices of :data:`SLICE_S`, so
a signal handler's exception (Ctrl-C, SIGTERM as KeyboardInterrupt) comes through at once, and
for at most its documented bound. A sink that fails or times out is a
:class:`~controllers.errors.RecordingError` naming it, raised once every sink has been closed.
"""

from __future__ import annotations

import atexit
import shutil
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from controllers.errors import RecordingError

#: seconds a sink gets at close to take everything logged (``flush(timeout_sec=…)``)
FLUSH_TIMEOUT_S = 5.0
#: seconds attaching a sink may take (the SDK tries a gRPC connection for 5 s, then goes on)
CONNECT_TIMEOUT_S = 10.0
#: seconds closing a sink may take (the SDK waits up to 5 s for a last gRPC connection attempt)
DISCONNECT_TIMEOUT_S = 10.0
#: seconds Rerun's shutdown at exit may take (it flushes every stream still open, and waited
#: for ever on a file writer stuck after a failed write); longer than the SDK's own 5 s gRPC
#: bound, so that only a stuck writer is cut short
EXIT_TIMEOUT_S = 10.0
#: every wait is in slices this long: a signal handler's exception comes through between them
SLICE_S = 0.1


@dataclass(frozen=True)
class Target:
    """One sink of a recording: a file (``path``) or a gRPC server (``url``), and ``label``, how
    the command line named it (``--save copy.rrd``, ``--connect rerun+http://…``)."""

    label: str
    path: Path | None = None
    url: str | None = None

    @property
    def is_file(self) -> bool:
        return self.path is not None

    def sink(self):
        """The Rerun sink."""
        return rr.FileSink(str(self.path)) if self.is_file else rr.GrpcSink(self.url)


def wait_for(call, seconds: float, what: str):
    """``call()`` in a daemon thread, waited for in slices of :data:`SLICE_S` (signals are
    answered), at most ``seconds``: its result, or its exception raised again; past the bound,
    :class:`RecordingError` ("``what``: no answer within … s"; the thread is left behind)."""
    box: dict = {}

    def run():
        try:
            box["result"] = call()
        except BaseException as exc:  # raised again in the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=run, name=f"rerun-wait {what}", daemon=True)
    thread.start()
    deadline = time.monotonic() + seconds
    while thread.is_alive():
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimedOut(f"{what}: no answer within {seconds:g} s")
        thread.join(min(SLICE_S, left))
    if "error" in box:
        raise box["error"]
    return box.get("result")


class TimedOut(RecordingError):
    """A wait of :func:`wait_for` that reached its bound (the call goes on in its thread)."""


_EXIT: list = []  # the bounded shutdown, once installed


def bound_the_exit() -> None:
    """Replace Rerun's shutdown at exit (``rr.rerun_shutdown``: it flushes every stream still
    open for as long as its sink needs, for ever on a stuck file writer) by the same call in
    a thread waited for at most :data:`EXIT_TIMEOUT_S` (once per process)."""
    if _EXIT:
        return
    shutdown = getattr(rr, "rerun_shutdown", None)
    if shutdown is None or not hasattr(rr, "unregister_shutdown"):
        return
    rr.unregister_shutdown()

    def bounded_shutdown():
        try:
            wait_for(shutdown, EXIT_TIMEOUT_S, "Rerun's shutdown")
        except (RecordingError, RuntimeError, KeyboardInterrupt):
            pass  # the process ends anyway; the sinks' failures were reported at close

    atexit.register(bounded_shutdown)
    _EXIT.append(bounded_shutdown)


def _free_space(path: Path) -> str:
    try:
        return f"{shutil.disk_usage(path.parent).free / 1e6:.1f} MB free there"
    except OSError:
        return "its folder cannot be read"


def failure(target: Target, exc: BaseException) -> str:
    """What went wrong with ``target``, in one line that names it."""
    text = " ".join(str(exc).split())
    if target.is_file:
        if isinstance(exc, TimedOut) or "timed out" in text:
            return (
                f"{target.label}: the file writer did not finish within {FLUSH_TIMEOUT_S:g} s "
                f"(a full disk? {_free_space(target.path)})"
            )
        return f"{target.label}: writing the file failed ({text}; {_free_space(target.path)})"
    if isinstance(exc, TimedOut) or "timed out" in text or "unable to connect" in text:
        return f"{target.label}: no viewer answered within {FLUSH_TIMEOUT_S:g} s"
    return f"{target.label}: {text}"


class Streams:
    """The recording's streams, one per :class:`Target` (module docstring); the recorder logs
    through it as through one ``rr.RecordingStream`` (log, send_columns, set_time, reset_time).
    Made with every sink attached (:data:`CONNECT_TIMEOUT_S` each); a sink that cannot be
    attached is a RecordingError, after the others were closed."""

    def __init__(self, app_id: str, targets, blueprint=None, recording_name=None) -> None:
        bound_the_exit()
        rid = str(uuid.uuid4())
        self._streams: list[tuple[Target, rr.RecordingStream]] = []
        try:
            for target in targets:
                stream = rr.RecordingStream(app_id, recording_id=rid)
                self._streams.append((target, stream))
                self._attach(target, stream, blueprint)
                if recording_name:
                    stream.send_recording_name(recording_name)
        except BaseException:
            self.abandon()
            raise

    @staticmethod
    def _attach(target: Target, stream, blueprint) -> None:
        sink = target.sink()

        def attach():
            stream.set_sinks(sink, default_blueprint=blueprint)

        try:
            wait_for(attach, CONNECT_TIMEOUT_S, target.label)
        except (RuntimeError, OSError) as exc:
            if target.is_file:
                raise RecordingError(failure(target, exc)) from None
            raise RecordingError(f"{target.label}: {' '.join(str(exc).split())}") from None

    # -- the recorder's calls, to every stream ------------------------------------------------
    def log(self, *args, **kwargs) -> None:
        for _, stream in self._streams:
            stream.log(*args, **kwargs)

    def send_columns(self, *args, **kwargs) -> None:
        for _, stream in self._streams:
            stream.send_columns(*args, **kwargs)

    def set_time(self, *args, **kwargs) -> None:
        for _, stream in self._streams:
            stream.set_time(*args, **kwargs)

    def reset_time(self) -> None:
        for _, stream in self._streams:
            stream.reset_time()

    # -- closing ---------------------------------------------------------------------------------
    def close(self) -> None:
        """Flush, then close, each stream: the files first, then the viewers, each bounded
        (:data:`FLUSH_TIMEOUT_S`, :data:`DISCONNECT_TIMEOUT_S`). Every sink is closed even if
        one fails; then RecordingError naming each sink that failed (idempotent). A file whose
        flush did not finish in time is closed in the background (its close would wait as
        long). A signal's KeyboardInterrupt goes through at once; the streams not closed yet
        are left to Rerun's shutdown at exit (:func:`bound_the_exit`)."""
        failed = []
        for target, stream in sorted(self._streams, key=lambda ts: not ts[0].is_file):
            stuck = False
            try:
                wait_for(
                    lambda s=stream: s.flush(timeout_sec=FLUSH_TIMEOUT_S),
                    FLUSH_TIMEOUT_S + 1,
                    target.label,
                )
            except (RuntimeError, OSError, RecordingError) as exc:
                failed.append(failure(target, exc))
                # a file writer that did not finish never will (its close would wait for
                # ever); a gRPC client's close is bounded by the SDK (5 s): waited for below
                stuck = target.is_file and (isinstance(exc, TimedOut) or "timed out" in str(exc))
            self._streams = [ts for ts in self._streams if ts[1] is not stream]
            if stuck:
                threading.Thread(target=stream.disconnect, daemon=True).start()
                continue
            try:
                wait_for(stream.disconnect, DISCONNECT_TIMEOUT_S, target.label)
            except (RuntimeError, OSError, RecordingError) as exc:
                if not failed or not failed[-1].startswith(target.label):
                    failed.append(failure(target, exc))
        if failed:
            raise RecordingError("; ".join(failed))

    def abandon(self) -> None:
        """Close every stream without waiting for its sink (a recorder that failed to start)."""
        for _, stream in self._streams:
            try:
                stream.flush(timeout_sec=0.0)  # started, not waited for
            except RuntimeError:
                pass
            threading.Thread(target=stream.disconnect, daemon=True).start()
        self._streams = []
