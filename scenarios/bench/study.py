"""Benchmark of study execution: the same study in-process, on a LocalCluster of 1 worker and of
2 workers, in one run; ratios against the in-process time (issue 9, §6).

    uv run scenarios/bench.py study [--replicates N] [--panda-replicates M] [--readme]

Free camera: study (a) (scenarios/studies/a_depth_error.toml) with ``--replicates`` draws per
cell (default 200: 11 400 runs); the throughput is Σ iterations / wall time (run-iterations/s).
Panda, ideal features: study (c) (c_panda_ideal.toml) with ``--panda-replicates`` (default 1:
30 runs of 600 steps); runs/min. The clusters are started before the clock starts (their
start-up time is printed apart) and the study is sent to them by address; each timing includes
the Parquet parts' writing; the compiled kernels (controllers/kernels.py) are loaded in every
process before the clock starts. Goals on these 2-core machines: ≥ 4 × 10⁶ run-iterations/s
on 2 workers and ≥ 1.8× the in-process rate, Dask's overhead ≤ 10 % at an equal number of
workers (1 worker vs in-process), the Panda (600-step cap) ≥ 300 runs/min. ``--readme``
writes the table into docs/studies.md.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import tomllib
from pathlib import Path

import numpy as np

from scenarios.core.paths import DOCS as DOCS_DIR
from scenarios.core.paths import STUDIES_DIR
from scenarios.core.readme_blocks import write_block
from scenarios.study.dataset import read_dataset
from scenarios.study.execute import execute
from scenarios.study.spec import StudySpec
from scenarios.study.spec_file import study_from_dict

STUDIES = STUDIES_DIR
DOCS = DOCS_DIR / "studies.md"


def spec(name: str, replicates: int, chunk_size: int, steps: int | None = None) -> StudySpec:
    path = STUDIES / name
    data = tomllib.loads(path.read_text())
    data.update(replicates=replicates, chunk_size=chunk_size, name=f"bench_{data['name']}")
    if steps is not None:
        data["steps"] = steps
    return study_from_dict(data, str(path), path.parent)


def timed(s: StudySpec, mode: str, address: str | None) -> tuple[float, int, int]:
    """(wall s, runs, Σ iterations) of the whole study in a fresh folder."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        execute(s, Path(tmp) / "d", workers=0 if address is None else None,
                scheduler=address, progress=False, say=lambda *_: None)  # fmt: skip
        wall = time.perf_counter() - t0
        table = read_dataset(Path(tmp) / "d")
        return wall, table.num_rows, int(np.sum(table.column("iterations").to_numpy()))


def measure(s: StudySpec) -> dict:
    from distributed import Client, LocalCluster

    from controllers.kernels import warm_up

    warm_up()  # the compiled kernels are loaded before the clock starts, here and on each worker
    out = {"in-process": timed(s, "in-process", None)}
    for n in (1, 2):
        t0 = time.perf_counter()
        with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1",
                          dashboard_address="127.0.0.1:0") as cluster:  # fmt: skip
            with Client(cluster.scheduler_address) as client:
                client.run(warm_up)
            start = time.perf_counter() - t0
            out[f"LocalCluster {n}"] = (*timed(s, f"dask{n}", cluster.scheduler_address), start)
    return out


def table(name: str, res: dict, panda: bool) -> list[str]:
    base = res["in-process"][0]
    lines = []
    for mode, (wall, runs, its, *start) in res.items():
        rate = f"{60 * runs / wall:.0f} runs/min" if panda else f"{its / wall / 1e6:.3f} M it/s"
        lines.append(
            f"| {name} | {mode} | {runs} | {its} | {wall:.2f} | {rate} | {wall / base:.3f} | "
            + (f"{start[0]:.1f}" if start else "—")
            + " |"
        )
    return lines


def overhead(res: dict) -> float:
    """(1-worker LocalCluster time / in-process time − 1), in %."""
    return 100 * (res["LocalCluster 1"][0] / res["in-process"][0] - 1)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--replicates", type=int, default=200)
    p.add_argument("--panda-replicates", type=int, default=1)
    p.add_argument("--readme", action="store_true")
    args = p.parse_args(argv)
    free = measure(spec("a_depth_error.toml", args.replicates, 1000))
    panda = measure(spec("c_panda_ideal.toml", args.panda_replicates, 5, steps=600))
    head = [
        "| study | where | runs | run-iterations | wall (s) | throughput | ÷ in-process | "
        "cluster start-up (s, not in wall) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    rows = head + table("(a) free camera", free, False) + table("(c) Panda ideal", panda, True)
    f2, p2 = free["LocalCluster 2"], panda["LocalCluster 2"]
    goals = [
        "",
        f"- free camera on 2 workers: {f2[2] / f2[0] / 1e6:.2f} × 10⁶ run-iterations/s "
        f"(goal ≥ 4), {free['in-process'][0] / f2[0]:.2f}× the in-process rate (goal ≥ 1.8)",
        f"- Dask's overhead on 1 worker: {overhead(free):+.1f} % (free camera), "
        f"{overhead(panda):+.1f} % (Panda) of the in-process time (goal ≤ 10 %)",
        f"- Panda, ideal features, 600 steps, 2 workers: {60 * p2[1] / p2[0]:.0f} runs/min "
        "(goal ≥ 300)",
    ]  # fmt: skip
    load = os.getloadavg()
    goals.append(
        f"- load average during the benchmark: {load[0]:.1f} / {load[1]:.1f} (1 / 5 min) on "
        f"{os.cpu_count()} cores: other processes on the machine make every rate lower and the "
        "ratios noisier"
    )
    text = "\n".join(rows + goals)
    print(text)
    if args.readme:
        write_block("studies-bench", "scenarios/bench.py study", text, readme=DOCS)
    return 0
