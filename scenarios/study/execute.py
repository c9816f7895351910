"""Running a study: its chunks on Dask distributed (or in-process), one Parquet part each.

The chunks missing from the output folder (:mod:`scenarios.study.dataset`) are computed by
:func:`scenarios.study.chunk.run_chunk` — in-process, on a LocalCluster of worker processes or
on a remote scheduler — and written by the client as they complete. Ctrl-C / SIGTERM end the
client with the parts written so far; ``--resume`` computes the rest.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from scenarios.study.chunk import run_chunk
from scenarios.study.dataset import done_chunks, prepare_out, write_part
from scenarios.study.spec import StudySpec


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
    resume: bool = False,
    progress: bool | None = None,
    say=print,
) -> ExecResult:
    """Compute the missing chunks of ``spec`` into ``out``: in-process (``workers == 0``), on
    a LocalCluster of ``workers`` processes (default: the number of cores) or on the scheduler
    at ``scheduler``. Ctrl-C / SIGTERM end it with the parts written so far (``interrupted``)."""
    done = prepare_out(spec, out, resume)
    todo = [c for c in spec.chunks() if c[0] not in done]
    t0 = time.perf_counter()
    bar = _bar(len(spec.chunks()), len(done), progress)
    try:
        if workers == 0 and scheduler is None:
            for k, a, b in todo:
                write_part(out, k, run_chunk(spec, k, a, b))
                bar.update(1)
        elif todo:
            _on_dask(spec, out, todo, workers, scheduler, bar, say)
    except KeyboardInterrupt:
        bar.close()
        return ExecResult(len(done_chunks(out)) - len(done), len(done), time.perf_counter() - t0,
                          True)  # fmt: skip
    bar.close()
    return ExecResult(len(todo), len(done), time.perf_counter() - t0)


def _bar(total: int, initial: int, progress: bool | None):
    from tqdm import tqdm

    quiet = not sys.stderr.isatty() if progress is None else not progress
    return tqdm(total=total, initial=initial, unit="chunk", disable=quiet, file=sys.stderr)


def _on_dask(spec, out, todo, workers, scheduler, bar, say) -> None:
    from distributed import Client, LocalCluster, as_completed

    cluster = None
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
        client = Client(scheduler, timeout="20s")
    futures = []
    try:
        say(f"Dask dashboard: {client.dashboard_link}")
        futures = [
            client.submit(run_chunk, spec, k, a, b, key=f"{spec.name}-{spec.text_hash}-{k}",
                          retries=2)
            for k, a, b in todo
        ]  # fmt: skip
        keys = {f.key: k for f, (k, _, _) in zip(futures, todo)}
        for fut in as_completed(futures):
            write_part(out, keys[fut.key], fut.result())
            fut.release()
            bar.update(1)
    finally:
        if futures:
            client.cancel(futures)
        client.close()
        if cluster is not None:
            cluster.close()
