"""Run a robustness study: thousands of servo runs from one study file, results as Parquet.

Usage: uv run scenarios/study.py SPEC.toml --out DIR [--workers N] [--scheduler ADDRESS]
       [--resume]

The study file (:mod:`scenarios.study.spec`; examples in scenarios/studies/) is validated before
anything runs: a bad file ends with exit status 2 and one line naming the key. Runs are
computed in chunks on Dask distributed — a LocalCluster of N worker processes on 127.0.0.1
(default N = the number of cores; ``--workers 0``: in-process, no Dask) or the cluster whose
scheduler is at ADDRESS (``tcp://host:8786``; every worker must have the project installed).
Each chunk is one Parquet part ``DIR/part-<chunk>.parquet``. Stopped (Ctrl-C, SIGTERM, a lost
worker), ``--resume`` computes only the missing chunks. Then:
``uv run scenarios/study_report.py DIR``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from controllers.errors import IBVSError
from scenarios.core.cli import OneLineParser, check_out_dir, handle_termination
from scenarios.study.dataset import read_dataset
from scenarios.study.execute import execute
from scenarios.study.spec_file import load_study


def parser() -> OneLineParser:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("spec", type=Path, metavar="SPEC.toml", help="the study file")
    p.add_argument("--out", type=Path, required=True, help="the data set's folder")
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="LocalCluster workers (default: cores; 0: in-process)",
    )
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="a Dask scheduler address")
    p.add_argument("--resume", action="store_true", help="compute only the missing chunks")
    p.add_argument("--progress", action="store_true", help="a progress bar even when not a tty")
    return p


def summary_line(name: str, out: Path, res) -> str:
    """One line: runs, chunks computed / found, time, and the outcome counts."""
    table = read_dataset(out)
    counts: dict[str, int] = {}
    for o in table.column("outcome").to_pylist():
        counts[o] = counts.get(o, 0) + 1
    n = table.num_rows
    shares = ", ".join(
        f"{k} {100 * v / n:.1f} %" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])
    )
    return (
        f"{name}: {n} runs; {res.computed} chunks computed, {res.skipped} already done, in "
        f"{res.seconds:.1f} s; {shares} → {out}"
    )


def main(argv=None) -> int:
    p = parser()
    args = p.parse_args(argv)
    try:
        if args.workers is not None and args.workers < 0:
            raise IBVSError(f"--workers must be ≥ 0, got {args.workers}")
        if args.workers is not None and args.scheduler is not None:
            raise IBVSError("--workers and --scheduler exclude each other")
        spec = load_study(args.spec)
        out = check_out_dir(args.out)
    except IBVSError as exc:
        p.error(str(exc))
    handle_termination()
    try:
        res = execute(
            spec,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            progress=True if args.progress else None,
        )
    except IBVSError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{p.prog}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    if res.interrupted:
        print(
            f"{p.prog}: interrupted; {res.computed + res.skipped} of {len(spec.chunks())} chunks "
            f"in {out}; finish with --resume",
            file=sys.stderr,
        )
        return 130
    print(summary_line(spec.name, out, res))
    return 0
