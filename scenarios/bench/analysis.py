"""Benchmark of the analysis and the free camera (prints; not a test).

1. 16-point Fig. 1 map at 0.5° (361×361): vectorized planar_stability_map (best of 5) vs
   the per-cell eigenvalue loop planar_stability_map_loop (best of 2) on every
   ``--loop-stride``-th row and column of the same grid, extrapolated per cell to the full
   grid (said so in the output); the ratio is printed.
2. Free-camera cost per iteration (6 points, the paper's stable case
   scenarios/cases/free_paper_stable.toml through the one runner, noise-free and σ = 1 px):
   the servo loop's own time per step (the runner's timings), best of 3.
3. Batch throughput of controllers.batch.servo_batch on the same scenario with ±5 % per-point
   depth errors (run-iterations per second).

    uv run scenarios/bench.py analysis
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from controllers.batch import servo_batch
from controllers.maps import planar_stability_map, planar_stability_map_loop
from scenarios.core.cli import OneLineParser, out_dir, positive_int
from scenarios.core.jsonio import write_json
from scenarios.core.runner import RunOptions, run
from scenarios.paper import common as pc
from scenarios.paper import fig1_planar_maps as f1


def run_all(loop_stride: int = 9, repeats: int = 5, seed: int = 0) -> dict:
    th, ph = f1.grids(0.5)
    P = f1.POINTS[:16]
    rng = np.random.default_rng(seed)
    t_vec = np.inf
    for _ in range(repeats):  # best of ``repeats``: robust to other load on the machine
        t = time.perf_counter()
        planar_stability_map(P, pc.K500, f1.N_TRUE, f1.D_TRUE, th, ph)
        t_vec = min(t_vec, time.perf_counter() - t)
    # the reference loop (one eigen-decomposition of Q per cell) on every loop_stride-th
    # row and column of the same grid, best of 2, extrapolated per cell to the full grid
    ths, phs = th[::loop_stride], ph[::loop_stride]
    t_loop_sample = np.inf
    for _ in range(2):
        t = time.perf_counter()
        planar_stability_map_loop(P, pc.K500, f1.N_TRUE, f1.D_TRUE, ths, phs)
        t_loop_sample = min(t_loop_sample, time.perf_counter() - t)
    loop_cells = ths.size * phs.size
    t_loop = t_loop_sample / loop_cells * th.size * ph.size
    per_it = {}
    for noise in (0.0, pc.fig4_noise_px()):
        scn = pc.free_paper("stable", noise_px=noise, steps=2000)
        best = np.inf
        for _ in range(3):
            res = run(scn, RunOptions(seed=1))
            best = min(best, 1e-3 * res.result.timings["loop_ms_per_step"])
        per_it["noise" if noise else "clean"] = {"us": 1e6 * best, "iterations": res.iterations}
    B, N = 256, 500
    scn = pc.free_paper("stable", steps=N)
    X, z_hat_star, T0 = pc.batch_problem(scn)
    t = time.perf_counter()
    res = servo_batch(
        X,
        np.tile(z_hat_star, (B, 1)) * (1 + rng.uniform(-0.05, 0.05, (B, len(X)))),
        T0,
        **pc.batch_settings(scn),
        check_every=10,  # decided runs leave the working set: measure the useful work
    )
    t_b = time.perf_counter() - t
    n_it = int(res.iterations.sum())
    return {
        "map_cells": int(th.size * ph.size),
        "map_vectorized_s": t_vec,
        "map_loop_sampled_cells": loop_cells,
        "map_loop_sample_s": t_loop_sample,
        "map_loop_extrapolated_s": t_loop,
        "map_speedup": t_loop / t_vec,
        "free_camera_us_per_iteration": per_it,
        "batch_runs": B,
        "batch_iterations": N,
        "batch_s": t_b,
        "batch_run_iterations_per_s": n_it / t_b,
        "batch_us_per_run_iteration": 1e6 * t_b / n_it,
    }


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=out_dir, default=Path("out/bench"))
    ap.add_argument("--loop-stride", type=positive_int, default=9)
    args = ap.parse_args(argv)
    r = run_all(args.loop_stride)
    print(
        f"16-point map 361×361 ({r['map_cells']} cells): vectorized {r['map_vectorized_s']:.3f} s"
        f" | per-cell loop {r['map_loop_extrapolated_s']:.1f} s (extrapolated from "
        f"{r['map_loop_sampled_cells']} cells of a sub-grid, {r['map_loop_sample_s']:.2f} s)"
        f" | speed-up {r['map_speedup']:.0f}×"
    )
    fc = r["free_camera_us_per_iteration"]
    print(
        f"free camera, 6 points: {fc['clean']['us']:.1f} µs/iteration noise-free, "
        f"{fc['noise']['us']:.1f} µs/iteration with σ = 1 px"
    )
    print(
        f"batch: {r['batch_runs']} runs × {r['batch_iterations']} iterations in "
        f"{r['batch_s']:.2f} s = {r['batch_run_iterations_per_s']:.0f} run-iterations/s "
        f"({r['batch_us_per_run_iteration']:.2f} µs per run-iteration)"
    )
    args.out.mkdir(parents=True, exist_ok=True)
    write_json((args.out / "bench_analysis.json"), r)
    return 0
