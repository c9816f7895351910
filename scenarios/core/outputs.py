"""The files of one run in ``out``: a lock, temporary names, one commit.

The run takes a lock file ``<out>/.<name>.lock`` (another live run of the same name into the
same folder is a clear ConfigurationError, before any work); the recording and the JSON are
written under temporary names (``.<name>.<pid>.partial.rrd/.json``) and renamed into place
together when both are complete, with signals held off during the renames. So every end of a
run leaves complete, valid outputs, and a run that never got to its end (a bad set-up, an
exception) leaves the previous ones untouched. A run without a recording removes a stale
``<name>.rrd``.
"""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

from controllers.errors import ConfigurationError


class OutputFiles:
    """The files of one run in ``out`` (see the module docstring): lock, temporaries, commit."""

    def __init__(self, out: Path, name: str, record: bool) -> None:
        self.out, self.name, self.record = Path(out), name, record
        self.json_path = self.out / f"{name}.json"
        self.rrd_path = self.out / f"{name}.rrd"
        tag = f".{name}.{os.getpid()}.partial"
        self.rrd_tmp = self.out / f"{tag}.rrd"
        self.json_tmp = self.out / f"{tag}.json"
        self.lock = self.out / f".{name}.lock"
        self._locked = False

    def acquire(self) -> OutputFiles:
        """Make the folder and take the lock (ConfigurationError if a live run holds it)."""
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigurationError(f"out {self.out}: cannot create the folder: {exc}") from None
        for _ in range(2):
            try:
                fd = os.open(self.lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                holder = _lock_holder(self.lock)
                if holder is not None:
                    raise ConfigurationError(
                        f"out {self.out}: another run (pid {holder}) is writing {self.name!r} "
                        f"there (lock {self.lock.name}); wait for it or choose another --out"
                    ) from None
                self.lock.unlink(missing_ok=True)  # left by a run that was killed
                continue
            except OSError as exc:
                raise ConfigurationError(f"out {self.out}: not writable: {exc}") from None
            with os.fdopen(fd, "w") as f:
                f.write(str(os.getpid()))
            self._locked = True
            return self
        raise ConfigurationError(f"out {self.out}: could not take the lock {self.lock.name}")

    def commit(self, summary: dict) -> None:
        """Write the JSON, then rename the outputs into place (signals held off)."""
        text = json.dumps(summary, indent=1, allow_nan=False)
        self.json_tmp.write_text(text)
        with signals_held():
            if self.record:
                self.json_path.unlink(missing_ok=True)  # never a new .rrd beside an old JSON
                self.rrd_tmp.replace(self.rrd_path)
            else:
                self.rrd_path.unlink(missing_ok=True)  # a stale recording of an older run
            self.json_tmp.replace(self.json_path)

    def release(self) -> None:
        """Remove the temporaries (if the run did not commit) and the lock."""
        for p in (self.rrd_tmp, self.json_tmp):
            p.unlink(missing_ok=True)
        if self._locked:
            self.lock.unlink(missing_ok=True)
            self._locked = False


def _lock_holder(lock: Path) -> int | None:
    """The pid of the live process that holds ``lock`` (None: stale or unreadable)."""
    try:
        pid = int(lock.read_text().strip() or "0")
    except (OSError, ValueError):
        return None
    if pid <= 0:
        return None
    if pid == os.getpid():
        return pid
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return None
    except PermissionError:
        return pid
    return pid


_HELD = frozenset(
    {signal.SIGINT, signal.SIGTERM, *([signal.SIGHUP] if hasattr(signal, "SIGHUP") else [])}
)


class signals_held:
    """Hold SIGINT/SIGTERM/SIGHUP while the outputs are renamed (delivered right after)."""

    def __enter__(self):
        self.old = signal.pthread_sigmask(signal.SIG_BLOCK, _HELD)

    def __exit__(self, *exc) -> None:
        signal.pthread_sigmask(signal.SIG_SETMASK, self.old)
