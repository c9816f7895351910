"""The files of one run in ``out``: a lock, temporary names, one commit.

* **Lock.** The run holds an OS lock (``flock``) on ``<out>/.<name>.lock`` for its whole
  duration; the kernel releases it when the process ends, however it ends (a SIGKILL, a
  container's pid 1), so only a live process can hold it. Another live run of the same name
  into the same folder is a one-line ConfigurationError, before any work. The pid in the file
  is only for that message. Taking the lock removes the temporaries of earlier writers of the
  name (they are dead: they no longer hold the lock).
* **Names.** A scenario name whose longest temporary file name does not fit the folder's file
  system (``NAME_MAX``) is refused when the outputs are made (:func:`check_name`).
* **Temporaries.** The recording and the JSON are written under temporary names
  (``.<name>.<pid>.partial.rrd/.json``) and renamed into place together when both are complete,
  with SIGINT/SIGTERM/SIGHUP held off during the renames (:class:`signals_held`). A run whose
  recording failed commits its JSON alone; a run without a recording removes a stale
  ``<name>.rrd``.
* **Failures.** An OSError while committing (a full disk) is an :class:`OutputWriteError`
  naming what was written (usually nothing: the previous outputs stay as they were).

So every end of a run leaves complete, valid outputs, and a run that never got to its end (a
bad set-up, an exception) leaves the previous ones untouched.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import signal
import threading
from pathlib import Path

from controllers.errors import ConfigurationError, IBVSError

__all__ = ["OutputFiles", "OutputWriteError", "check_name", "signals_held"]

#: the widest pid a temporary name may hold (2**31 - 1: ten digits)
PID_DIGITS = 10
_LONGEST_SUFFIX = f".{'9' * PID_DIGITS}.partial.json"  # the longest name: "." + name + this


class OutputWriteError(IBVSError):
    """An output of a run could not be written (a full disk, a failed recording sink).
    ``written``: the files that were written all the same (e.g. the JSON without its
    recording), and only those; ``result``: the run's result when it got that far."""

    def __init__(self, message: str, written: tuple[Path, ...] = (), result=None) -> None:
        super().__init__(message)
        self.written = tuple(written)
        self.result = result


def name_max(out: Path) -> int:
    """The longest file name (bytes) the file system of ``out`` (or of its nearest existing
    ancestor) takes; 255 when it does not say."""
    probe = Path(out).absolute()
    try:
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        limit = os.pathconf(probe, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255
    return limit if isinstance(limit, int) and limit > 0 else 255


def check_name(out: Path, name: str) -> None:
    """ConfigurationError unless every file of the run ``name`` (the longest:
    ``.<name>.<pid>.partial.json``) fits the file-name limit of ``out``'s file system."""
    limit = name_max(out)
    need = len(os.fsencode(f".{name}{_LONGEST_SUFFIX}"))
    if need > limit:
        room = limit - len(os.fsencode(f".{_LONGEST_SUFFIX}"))
        raise ConfigurationError(
            f"scenario name {name[:24]}… ({len(os.fsencode(name))} bytes) is too long for the "
            f"file system of --out {out}: its temporary file .<name>.<pid>.partial.json needs "
            f"{need} bytes, the limit is {limit}; use a name of at most {room} bytes"
        )


class OutputFiles:
    """The files of one run in ``out`` (see the module docstring): lock, temporaries, commit."""

    def __init__(self, out: Path, name: str, record: bool) -> None:
        check_name(out, name)
        self.out, self.name, self.record = Path(out), name, record
        self.json_path = self.out / f"{name}.json"
        self.rrd_path = self.out / f"{name}.rrd"
        tag = f".{name}.{os.getpid()}.partial"
        self.rrd_tmp = self.out / f"{tag}.rrd"
        self.json_tmp = self.out / f"{tag}.json"
        self.lock = self.out / f".{name}.lock"
        self.written: tuple[Path, ...] = ()  # what the commit has put in place so far
        self._fd: int | None = None

    def acquire(self) -> OutputFiles:
        """Make the folder, take the lock (ConfigurationError if a live run holds it) and
        remove the temporaries that dead writers of this name left."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"out {self.out}: cannot create the folder: {exc}") from None
        for _ in range(8):  # the holder may remove the file between our open and our flock
            fd = self._open_lock()
            if self._lock(fd):
                self._fd = fd
                self._note_pid(fd)
                self._remove_stale()
                return self
        raise ConfigurationError(f"out {self.out}: could not take the lock {self.lock.name}")

    def _open_lock(self) -> int:
        try:
            return os.open(self.lock, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise ConfigurationError(f"out {self.out}: not writable: {exc}") from None

    def _lock(self, fd: int) -> bool:
        """Lock ``fd`` (True), or False if the file was replaced meanwhile (try again)."""
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _pid_in(fd)
            os.close(fd)
            who = "another run" + ("" if holder is None else f" (pid {holder})")
            raise ConfigurationError(
                f"out {self.out}: {who} is writing {self.name!r} there (lock {self.lock.name}); "
                "wait for it or choose another --out"
            ) from None
        except OSError as exc:  # e.g. a file system without locks
            os.close(fd)
            raise ConfigurationError(
                f"out {self.out}: cannot lock {self.lock.name}: {exc}"
            ) from None
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(self.lock))
        except OSError:
            same = False
        if not same:
            os.close(fd)
        return same

    @staticmethod
    def _note_pid(fd: int) -> None:
        try:  # for the message of a run refused meanwhile; the lock itself is the flock
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
        except OSError:
            pass  # a full disk: the lock holds all the same

    def _remove_stale(self) -> None:
        stale = re.compile(rf"\.{re.escape(self.name)}\.\d+\.partial\.(rrd|json)")
        try:
            names = [p for p in self.out.iterdir() if stale.fullmatch(p.name)]
        except OSError:
            return
        for p in names:
            try:
                p.unlink(missing_ok=True)
            except OSError:
                pass

    def commit(self, summary: dict, recorded: bool = True) -> tuple[Path, ...]:
        """Write the JSON, then rename the outputs into place (signals held off); the files put
        in place. ``recorded`` False: the recording failed, the JSON goes alone (and a stale
        ``<name>.rrd`` is removed, as without a recording). OutputWriteError on an OSError."""
        text = json.dumps(summary, indent=1, allow_nan=False)
        with_rrd = self.record and recorded
        try:
            self.json_tmp.write_text(text)
            with signals_held():
                if with_rrd:
                    self.json_path.unlink(missing_ok=True)  # never a new .rrd beside an old JSON
                    self.rrd_tmp.replace(self.rrd_path)
                    self.written = (self.rrd_path,)
                else:
                    self.rrd_path.unlink(missing_ok=True)  # a stale recording of an older run
                self.json_tmp.replace(self.json_path)
                self.written = (self.json_path, *self.written)
        except OSError as exc:
            done = (
                ", ".join(map(str, self.written))
                if self.written
                else "nothing (the previous outputs are as they were)"
            )
            raise OutputWriteError(
                f"could not write the outputs of {self.name!r} in {self.out}: "
                f"{exc.strerror or exc} ({type(exc).__name__}); written: {done}",
                self.written,
            ) from None
        return self.written

    def release(self) -> None:
        """Remove the temporaries (if the run did not commit) and release the lock."""
        for p in (self.rrd_tmp, self.json_tmp):
            try:
                p.unlink(missing_ok=True)
            except OSError:
                pass
        if self._fd is not None:
            try:
                self.lock.unlink(missing_ok=True)  # while held: nobody takes a removed file
            except OSError:
                pass
            os.close(self._fd)  # releases the flock
            self._fd = None


def _pid_in(fd: int) -> int | None:
    """The pid written in the lock file (None: none, or unreadable)."""
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() and int(text) > 0 else None


_HELD = frozenset(
    {signal.SIGINT, signal.SIGTERM, *([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])}
)


class signals_held:
    """Hold SIGINT/SIGTERM/SIGHUP during a critical section (the renames): each one that
    arrives is delivered right after it, to the handler that was in place.

    Blocking them on this thread is not enough (the kernel hands a process's signal to any
    thread that does not block it, e.g. one of Rerun's, and Python then runs the handler in
    the main thread at once), so in the main thread their Python handlers are also replaced,
    for the section, by one that only notes the signal; the notes are delivered on exit."""

    def __enter__(self) -> signals_held:
        self.noted: list[int] = []
        self.handlers: dict[int, object] = {}
        self.active = True
        if threading.current_thread() is threading.main_thread():
            for sig in _HELD:
                if signal.getsignal(sig) is not None:  # None: a handler not set from Python
                    self.handlers[sig] = signal.signal(sig, self._note)
        self.old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)
        return self

    def _note(self, signum, frame) -> None:
        if self.active:
            self.noted.append(signum)
        else:  # the section is over but this handler is not yet replaced: pass it on
            self._deliver(signum, frame)

    def _deliver(self, signum, frame=None) -> None:
        """Hand ``signum`` to the handler in place now (the one saved, while ours is)."""
        handler = signal.getsignal(signum)
        if handler == self._note:
            handler = self.handlers.get(signum, signal.SIG_DFL)
        if callable(handler):
            handler(signum, frame)
        elif handler == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            signal.raise_signal(signum)

    def __exit__(self, *exc) -> None:
        signal.pthread_sigmask(signal.SIG_SETMASK, self.old)
        self.active = False  # from here on, a signal goes on to the handler that was in place
        for sig, handler in self.handlers.items():
            # a handler that ran meanwhile may have replaced ours: its choice stays
            if signal.getsignal(sig) == self._note:
                signal.signal(sig, handler)
        for sig in dict.fromkeys(self.noted):
            self._deliver(sig)
