"""Throughput of the batch free camera: the compiled kernel (controllers.kernels), the numpy
batch (controllers.batch.servo_batch) and the single loop, in one run.

The paper's unstable case with per-run depth errors (uniform ±5 % per point), runs that last
the whole horizon (no early decision): run-iterations per second on one core (the process is
pinned to one CPU, NUMBA_NUM_THREADS=1) for DESIRED, CURRENT and MEAN L̂, the monitor and the
set-up (L̂*⁺, the prediction at s*) included, beside the single servo loop (the one runner on
the same scenario, scenarios/cases/free_paper_unstable.toml: the loop's own time per step).
Goals (issue 17): the kernel ≥ 5 × 10⁶ run-iterations/s with DESIRED, ≥ 2 × 10⁶ with CURRENT /
MEAN. Also the kernel's start: its first call in a new process with an empty numba cache
(compile) and with the cache on disk (load).

    uv run scenarios/bench.py batch [--runs B] [--steps N] [--rounds R] [--readme]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import replace

import numpy as np

from controllers.batch import servo_batch
from controllers.ibvs import InteractionChoice
from controllers.outcome import OutcomeCriteria
from scenarios.core.paths import ROOT
from scenarios.core.progress import progress
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc

GOALS = {"desired": 5e6, "current": 2e6, "mean": 2e6}


def criteria(steps: int) -> OutcomeCriteria:
    """Tolerances no run reaches: every run lasts the horizon (a fixed amount of work)."""
    return OutcomeCriteria(
        feature_tol_px=1e-300,
        translation_tol=1e-300,
        rotation_tol=1e-300,
        twist_dead=1e-300,
        max_translation=10.0,
        divergence_floor_px=1e9,
        max_iterations=steps,
    )


@contextmanager
def one_core():
    """Pin this process to one CPU (numpy's BLAS and the kernels alike) while measuring."""
    get = getattr(os, "sched_getaffinity", None)
    if get is None:
        yield
        return
    cpus = get(0)
    os.sched_setaffinity(0, {min(cpus)})
    try:
        yield
    finally:
        os.sched_setaffinity(0, cpus)


def problem(B: int, steps: int):
    base = pc.free_paper("unstable", criteria=criteria(steps), steps=steps)
    X, z_hat_star, T0 = pc.batch_problem(base)
    rng = np.random.default_rng(0)
    zh = z_hat_star * (1 + rng.uniform(-0.05, 0.05, (B, len(z_hat_star))))
    return base, X, zh, T0


def measure(B: int, steps: int, rounds: int = 3) -> dict:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")  # read when a kernel imports numba
    from controllers.kernels import servo_batch_kernel

    base, X, zh, T0 = problem(B, steps)
    rows = {}
    with one_core():
        for choice in progress(list(InteractionChoice), desc="bench_batch", unit="law"):
            scn = replace(base, choice=choice)
            kw = pc.batch_settings(scn)
            servo_batch_kernel(X, zh[:2], T0, **kw)  # compiled (or loaded) before timing
            kernel, batch, single = [], [], []
            for _ in range(rounds):  # interleaved: load drifts hit all alike
                t = time.perf_counter()
                res = servo_batch_kernel(X, zh, T0, **kw)
                kernel.append(res.iterations.sum() / (time.perf_counter() - t))
                t = time.perf_counter()
                ref = servo_batch(X, zh, T0, **kw)
                batch.append(ref.iterations.sum() / (time.perf_counter() - t))
                one = run(scn, RunOptions())
                single.append(1e3 / one.result.timings["loop_ms_per_step"])
            rows[choice.value] = {
                "kernel": float(np.median(kernel)),
                "batch": float(np.median(batch)),
                "single": float(np.median(single)),
                "same_outcomes": res.outcomes == ref.outcomes
                and bool(np.array_equal(res.iterations, ref.iterations)),
            }
    return {"runs": B, "steps": steps, "rounds": rounds, "rows": rows, "start": start_times()}


#: the first kernel call of a new process: numba's import and the compile (or the cache load)
_FIRST_CALL = """
import time
import numpy as np
from controllers.kernels import servo_batch_kernel, servo_single_kernel
from scenarios.bench.batch import criteria, problem
from scenarios.paper import common as pc
base, X, zh, T0 = problem(4, 20)
kw = pc.batch_settings(base)
t = time.perf_counter()
for choice in ("desired", "current", "mean"):
    servo_batch_kernel(X, zh, T0, **{**kw, "choice": choice})
servo_single_kernel(X, zh[0], T0, **kw)
first = time.perf_counter() - t
t = time.perf_counter()
servo_single_kernel(X, zh[0], T0, **kw)
print(first, time.perf_counter() - t)
"""


def start_times() -> dict:
    """Seconds of the kernels' first call (every law, and the single run) in a new process:
    ``cold`` with an empty numba cache (compile), ``warm`` with the cache that run left
    (load); ``call``: a later call in the same process (a 20-iteration single run)."""
    env = {**os.environ, "NUMBA_NUM_THREADS": "1"}
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        out = []
        for _ in range(2):
            proc = subprocess.run(
                [sys.executable, "-c", _FIRST_CALL],
                capture_output=True,
                text=True,
                cwd=ROOT,
                env=env,
                check=True,
            )
            out.append([float(x) for x in proc.stdout.split()])
    return {"cold_s": out[0][0], "warm_s": out[1][0], "call_s": out[1][1]}


def start_line(s: dict) -> str:
    return (
        f"Kernel start (first call in a new process, every law): cold (compile, empty numba "
        f"cache) {s['cold_s']:.1f} s, warm (numba's disk cache) {s['warm_s']:.2f} s; a later "
        f"call: {1e3 * s['call_s']:.2f} ms."
    )


def block(r: dict) -> str:
    lines = [
        f"Batch free camera, {r['runs']} runs × {r['steps']} iterations of the paper's unstable "
        "case with ±5 % per-point depth errors, on one core, set-up and monitor included, "
        f"median of {r['rounds']} interleaved rounds (`uv run scenarios/bench.py batch`):",
        "",
        "| L̂ | kernel (run-iterations/s) | numpy batch (run-iterations/s) | single loop "
        "(iterations/s) | kernel / numpy | kernel / single | goal | met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in r["rows"].items():
        goal = GOALS[name]
        lines.append(
            f"| {name} | {row['kernel']:.3g} | {row['batch']:.3g} | {row['single']:.3g} | "
            f"{row['kernel'] / row['batch']:.1f}× | {row['kernel'] / row['single']:.0f}× | "
            f"{goal:.0e} | {'yes' if row['kernel'] >= goal else '**no**'} |"
        )
    same = all(row["same_outcomes"] for row in r["rows"].values())
    lines += [
        "",
        f"Kernel and numpy batch: {'the same' if same else '**different**'} outcomes and "
        "iterations in every run. " + start_line(r["start"]),
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=2048)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--readme", action="store_true", help="rewrite the docs block")
    args = ap.parse_args(argv)
    if min(args.runs, args.steps, args.rounds) < 1:
        ap.error("--runs, --steps and --rounds must be ≥ 1")
    text = block(measure(args.runs, args.steps, args.rounds))
    print(text)
    if args.readme:
        write_block("batch-speed", "scenarios/bench.py batch", text)
    return 0
