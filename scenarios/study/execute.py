"""Running a study: its chunks on Dask distributed (or in-process), one Parquet part each.

The chunks missing from the output folder (:mod:`scenarios.study.dataset`: only verified parts
count) are computed by :func:`scenarios.study.chunk.run_chunk` — in-process, on a LocalCluster
of worker processes on 127.0.0.1 or on a remote scheduler (``tcp://`` on a trusted network,
``tls://`` with a :class:`distributed.security.Security`) — and written by the client as they
complete, at most :data:`WINDOW` (or twice the cluster's threads) tasks in flight. Ctrl-C /
SIGTERM end the client with the parts written so far; ``--resume`` computes the rest. A signal
while the LocalCluster starts (or while it stops) is held until it has started (stopped), so
that its processes are always stopped; a second signal is not held.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from controllers.errors import IBVSError
from scenarios.study.chunk import run_chunk
from scenarios.study.dataset import prepare_out, write_part
from scenarios.study.spec import StudySpec

#: the most chunks in flight on a cluster (at least twice its threads): the client's memory and
#: the scheduler's task list stay bounded whatever the study's size
WINDOW = 256


@dataclass(frozen=True)
class ExecResult:
    """What :func:`execute` did: chunks computed, chunks found done, wall time (s), stopped?"""

    computed: int
    skipped: int
    seconds: float
    interrupted: bool = False


def execute(
    spec: StudySpec,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    security=None,
    resume: bool = False,
    progress: bool | None = None,
    say=print,
) -> ExecResult:
    """Compute the missing chunks of ``spec`` into ``out``: in-process (``workers == 0``), on
    a LocalCluster of ``workers`` processes (default: the number of cores) or on the scheduler
    at ``scheduler`` (``security``: a distributed.security.Security for a ``tls://`` one).
    Ctrl-C / SIGTERM end it with the parts written so far (``interrupted``)."""
    done = prepare_out(spec, out, resume, say=say)
    todo = [c for c in spec.chunks() if c[0] not in done]
    t0 = time.perf_counter()
    bar = _bar(len(spec.chunks()), len(done), progress)
    written = [0]

    def store(k: int, a: int, b: int, table) -> None:
        write_part(out, k, table, spec.study_hash, a, b)
        written[0] += 1
        bar.update(1)

    try:
        if workers == 0 and scheduler is None:
            for k, a, b in todo:
                try:
                    table = run_chunk(spec, k, a, b)
                except Exception as exc:
                    raise _failed(k, a, b, exc) from exc
                store(k, a, b, table)
        elif todo:
            _on_dask(spec, todo, workers, scheduler, security, store, say)
    except KeyboardInterrupt:
        bar.close()
        return ExecResult(written[0], len(done), time.perf_counter() - t0, True)
    bar.close()
    return ExecResult(written[0], len(done), time.perf_counter() - t0)


def _failed(k: int, a: int, b: int, exc: BaseException) -> IBVSError:
    """A chunk that raised, as one line (its parts so far are kept; --resume retries)."""
    msg = " ".join(str(exc).split())
    kind = "" if isinstance(exc, IBVSError) else f"{type(exc).__name__}: "
    return IBVSError(
        f"chunk {k} (runs {a}–{b - 1}) failed: {kind}{msg}; the parts written so far are kept "
        "(--resume computes the rest)"
    )


def _bar(total: int, initial: int, progress: bool | None):
    from tqdm import tqdm

    quiet = not sys.stderr.isatty() if progress is None else not progress
    return tqdm(total=total, initial=initial, unit="chunk", disable=quiet, file=sys.stderr)


@contextmanager
def _signals_held(reraise: bool = True):
    """SIGINT / SIGTERM / SIGHUP held while the block runs (a second one is not), then raised
    as KeyboardInterrupt (``reraise``) or dropped."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sigs = [s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s]
    old = {s: signal.getsignal(s) for s in sigs}
    got: list[int] = []

    def hold(signum, frame):
        if got:  # a second signal: the user insists
            raise KeyboardInterrupt(signal.Signals(signum).name)
        got.append(signum)

    for s in sigs:
        signal.signal(s, hold)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
    if got and reraise:
        raise KeyboardInterrupt(signal.Signals(got[0]).name)


def _check_workers(client, spec: StudySpec) -> None:
    """The workers of a remote cluster run the client's versions (the package's, Python's and
    the libraries' of :func:`scenarios.study.identity.code_version`), else IBVSError (one
    line). Not the source hash: each side hashes the files on its disk when first asked, so a
    checkout edited in between would differ although what each imported did not (the workers
    must run the same commit: docs/studies.md). Workers that join later are not checked."""
    from scenarios.study.identity import versions

    try:
        got = client.run(versions)
    except Exception as exc:
        raise IBVSError(
            f"the workers cannot say which code they run ({type(exc).__name__}: "
            f"{' '.join(str(exc).split())}): install the project on them (docs/studies.md)"
        ) from None
    mine = {k: v for k, v in spec.code_version.items() if k != "source"}
    for worker, version in sorted(got.items()):
        if version != mine:
            diff = [k for k in mine if version.get(k) != mine[k]]
            raise IBVSError(
                f"worker {worker} runs other code than this client ({', '.join(diff)} differ): "
                "install the same commit and libraries on every worker"
            )


def _on_dask(spec, todo, workers, scheduler, security, store, say) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = client = None
    live: dict = {}  # future key -> (k, a, b)
    try:
        with _signals_held():
            if scheduler is None:
                cluster = LocalCluster(
                    n_workers=workers or os.cpu_count() or 1,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",
                )
                client = Client(cluster)
            else:
                client = Client(scheduler, security=security, timeout="20s")
        if scheduler is not None:
            _check_workers(client, spec)
        say(f"Dask dashboard: {client.dashboard_link}")
        window = max(WINDOW, 2 * sum(client.nthreads().values()))
        pending = iter(todo)
        futures = as_completed()

        def submit() -> None:
            chunk = next(pending, None)
            if chunk is not None:
                k, a, b = chunk
                fut = client.submit(run_chunk, spec, k, a, b, retries=2,
                                    key=f"{spec.name}-{spec.study_hash}-{k}")  # fmt: skip
                live[fut.key] = (fut, chunk)
                futures.add(fut)

        for _ in range(window):
            submit()
        for fut in futures:
            _, (k, a, b) = live.pop(fut.key)
            try:
                table = fut.result()
            except Exception as exc:
                raise _failed(k, a, b, exc) from exc
            store(k, a, b, table)
            fut.release()
            submit()
    finally:
        with _signals_held(reraise=False):
            if client is not None:
                if live:
                    client.cancel([f for f, _ in live.values()])
                client.close()
            if cluster is not None:
                cluster.close()
