"""Throughput of the batch free camera (controllers.batch.servo_batch) against the single loop.

The paper's unstable case with per-run depth errors (uniform ±5 % per point), runs that last
the whole horizon (no early decision): run-iterations per second on one core for DESIRED,
CURRENT and MEAN L̂, beside the single servo loop (the one runner on the same scenario,
scenarios/cases/free_paper_unstable.toml: the loop's own time per step), in one run. Goals
(issue 8): ≥ 10⁶ run-iterations/s with DESIRED, ≥ 3 × 10⁵ with CURRENT / MEAN.

    uv run scenarios/bench.py batch [--runs B] [--steps N] [--readme]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from controllers.batch import servo_batch
from controllers.ibvs import InteractionChoice
from controllers.outcome import OutcomeCriteria
from scenarios.core.progress import progress
from scenarios.core.readme_blocks import write_block
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc

GOALS = {"desired": 1e6, "current": 3e5, "mean": 3e5}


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


def measure(B: int, steps: int, rounds: int = 3) -> dict:
    base = pc.free_paper("unstable", criteria=criteria(steps), steps=steps)
    X, z_hat_star, T0 = pc.batch_problem(base)
    rng = np.random.default_rng(0)
    zh = z_hat_star * (1 + rng.uniform(-0.05, 0.05, (B, len(z_hat_star))))
    rows = {}
    for choice in progress(list(InteractionChoice), desc="bench_batch", unit="law"):
        scn = replace(base, choice=choice)
        batch, single = [], []
        for _ in range(rounds):  # interleaved: load drifts hit both alike
            t = time.perf_counter()
            res = servo_batch(X, zh, T0, **pc.batch_settings(scn))
            batch.append(res.iterations.sum() / (time.perf_counter() - t))
            one = run(scn, RunOptions())
            single.append(1e3 / one.result.timings["loop_ms_per_step"])
        rows[choice.value] = {
            "batch": float(np.median(batch)),
            "single": float(np.median(single)),
            "undecided": int(sum(o is None or o.value == "iteration_cap" for o in res.outcomes)),
        }
    return {"runs": B, "steps": steps, "rounds": rounds, "rows": rows}


def block(r: dict) -> str:
    lines = [
        f"Batch free camera, {r['runs']} runs × {r['steps']} iterations of the paper's unstable "
        "case with ±5 % per-point depth errors, on one core, median of "
        f"{r['rounds']} interleaved rounds (`uv run scenarios/bench.py batch`):",
        "",
        "| L̂ | batch (run-iterations/s) | single loop (iterations/s) | batch / single | goal | "
        "met |",
        "|---|---|---|---|---|---|",
    ]
    for name, row in r["rows"].items():
        goal = GOALS[name]
        lines.append(
            f"| {name} | {row['batch']:.3g} | {row['single']:.3g} | "
            f"{row['batch'] / row['single']:.0f}× | {goal:.0e} | "
            f"{'yes' if row['batch'] >= goal else '**no**'} |"
        )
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
